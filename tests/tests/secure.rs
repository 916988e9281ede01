//! A secured swarm (`--secure`): QUIC links only (TLS 1.3), mutual authentication with the
//! run's CA, and the deny-by-default access control generated from the run. The
//! real binaries on loopback; intruders are zenoh sessions of this test.
//!
//! The same attack runs against a plain swarm too, where it must succeed (the
//! run's result changes, the intruder hears the run, its tokens are seen): so the
//! secured run's unchanged result means the defences held, not that the attack
//! was harmless.

use std::path::{Path, PathBuf};

use std::time::Duration;

use bus::zenoh;
use e2e::*;
use protocol::*;

const ROBOTS: usize = 4;
const POPULATION: u32 = 8;
const ITERATIONS: u32 = 3;
const SPAN: f64 = 3.0;

/// Certificates of run `run` in `dir/certs`, and the CA that made them.
fn certs(run: &str, dir: &Path) -> (PathBuf, coordinator::certs::Ca) {
    let out = dir.join("certs");
    let plan = coordinator::certs::Issue {
        run: run.into(),
        robots: ROBOTS as u16,
        valid_for: Duration::from_secs(3600),
        sans: vec![],
        sans_of: Default::default(),
    };
    let (_, ca) = coordinator::certs::write_keeping_ca(&plan, &out).unwrap();
    (out, ca)
}

/// The flags that secure a process with `secure`, if given.
fn secure_flags(secure: Option<&Path>) -> Vec<String> {
    match secure {
        Some(d) => strings(&["--secure", d.to_str().unwrap()]),
        None => vec![],
    }
}

/// The world of a small run, secured with `secure` if given; returns it and its
/// endpoint.
fn start_world(run: &str, dir: &Path, secure: Option<&Path>) -> (Proc, String) {
    let scheme = if secure.is_some() { "quic" } else { "tcp" };
    let endpoint = format!("{scheme}/127.0.0.1:{}", free_port());
    let mut args = strings(&["--run", run, "--listen", &endpoint, "--patience", "60"]);
    args.extend(secure_flags(secure));
    (spawn("sim-world", "world", &args, dir), endpoint)
}

/// The agents and the coordinator of the run whose world is at `endpoint`.
fn start_swarm(run: &str, dir: &Path, endpoint: &str, secure: Option<&Path>) -> Vec<Proc> {
    let with = |mut v: Vec<String>| {
        v.extend(secure_flags(secure));
        v
    };
    let mut procs = Vec::new();
    for i in 0..ROBOTS {
        procs.push(spawn(
            "robot-agent",
            &format!("agent-{i}"),
            &with(strings(&[
                "--run",
                run,
                "--id",
                &i.to_string(),
                "--connect",
                endpoint,
                "--patience",
                "60",
            ])),
            dir,
        ));
    }
    let mut args = run_args(ROBOTS, POPULATION, ITERATIONS, SPAN, &dir.join("out"));
    args.extend(zenoh_args(run, endpoint));
    procs.push(spawn("coordinator", "coordinator", &with(args), dir));
    procs
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap()
}

/// A peer's session configuration: the swarm's own (gossip, so it meets every
/// peer), plus QUIC (TLS 1.3) with `ca` trusted and `identity` (certificate, key) shown if
/// given, giving up with an error if the first link fails.
fn intruder_config(endpoint: &str, tls: Option<(&Path, Option<(&Path, &Path)>)>) -> zenoh::Config {
    let scheme = if tls.is_some() { "quic" } else { "tcp" };
    // A QUIC listener needs a certificate: a peer without one only dials.
    let listen = match tls {
        Some((_, None)) => vec![],
        _ => vec![format!("{scheme}/127.0.0.1:0")],
    };
    let args = bus::ZenohArgs {
        connect: vec![endpoint.to_string()],
        listen,
        config: None,
        lease_ms: 1000,
        mode: bus::Mode::Peer,
        secure: None,
        identity: None,
    };
    let mut c = bus::config(&args, &[], &[]).unwrap();
    let mut set = |k: &str, v: String| c.insert_json5(k, &v).unwrap();
    set("connect/timeout_ms", "3000".into());
    set("connect/exit_on_failure", "true".into());
    if let Some((ca, identity)) = tls {
        let s = |p: &Path| serde_json::to_string(p.to_str().unwrap()).unwrap();
        set("transport/link/tls/root_ca_certificate", s(ca));
        if let Some((cert, key)) = identity {
            for side in ["listen", "connect"] {
                set(&format!("transport/link/tls/{side}_certificate"), s(cert));
                set(&format!("transport/link/tls/{side}_private_key"), s(key));
            }
            set("transport/link/tls/enable_mtls", "true".into());
        }
    }
    c
}

/// What the attackers saw.
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
struct Seen {
    /// Messages the forging peers sent.
    sent: u64,
    /// Samples of the run the outsider (a valid certificate, its name not in the ACL) received.
    outsider_heard: u64,
    /// Samples of the run the impostor (agent 1's certificate) received.
    impostor_heard: u64,
    /// Whether the outsider's liveliness tokens were seen by the impostor.
    outsider_tokens_seen: bool,
    /// Forged messages a witness (a member with agent 2's certificate, listening
    /// to everything) received: fake bests, Done for robot 3, blind readings.
    forgeries_arrived: u64,
}

/// Whether a sample is one of the attack's forgeries.
fn forged(run: &str, key: &str, bytes: &[u8]) -> bool {
    match keys::parse(run, key) {
        Some(keys::Key::Best(_)) => {
            decode::<ParticleBest>(bytes).is_ok_and(|b| b.fitness == 0.9999)
        }
        Some(keys::Key::Command(_)) => decode::<Command>(bytes)
            .is_ok_and(|c| c.intent == Intent::Done && c.left == 0.25 && c.right == -0.25),
        Some(keys::Key::Observation(_)) => {
            decode::<Observation>(bytes).is_ok_and(|o| o.readings == [4000.0; 9])
        }
        _ => false,
    }
}

/// Who attacks which run (see [`attack`]).
#[derive(serde::Serialize, serde::Deserialize)]
struct Attack {
    run: String,
    endpoint: String,
    /// The run's CA certificate, for a secured run.
    ca: Option<PathBuf>,
    /// The outsider's (certificate, key), for a secured run.
    outsider: Option<(PathBuf, PathBuf)>,
    /// The certificate folder whose `agent-1` the impostor uses.
    impostor: Option<PathBuf>,
    /// Also forge observations and commands.
    forge_robots: bool,
}

/// Attacks run `run` at `endpoint` until `stop`, once it has told `ready`:
/// - the outsider (`outsider`: (certificate, key) of a name not in the ACL, or
///   a plain session for a plain swarm) publishes, for every particle and
///   iteration, a best with fitness 0.9999 at the origin (the first best of an
///   (iteration, particle) is the one an agent keeps, so in a plain swarm these
///   win), blind observations for every robot, and liveliness tokens of an agent
///   and a world that do not exist;
/// - the impostor (`impostor`: agent 1's folder, or plain) says Done for robot 3
///   on robot 3's own command key and gives robot 3 a blind robot's readings on
///   its own observation key, whenever robot 3 gets an observation.
///
/// Without `forge_robots`, only the bests and the tokens. (A plain swarm given
/// the forged observations once stalled: each agent took the forged tick-0
/// observation for a new one and dropped the evaluation in progress, so none
/// ever finished. An agent now drops an observation older than the newest it
/// answered, and the plain run below ends under every forgery.)
fn attack(
    a: Attack,
    ready: impl FnOnce(),
    mut progress: impl FnMut(&Seen),
    stop: impl Fn() -> bool,
) -> Seen {
    let Attack {
        run,
        endpoint,
        ca,
        outsider,
        impostor,
        forge_robots,
    } = a;
    let (run, endpoint, ca) = (run.as_str(), endpoint.as_str(), ca.as_deref());
    runtime().block_on(async {
        let tls = ca.map(|ca| (ca, outsider.as_ref().map(|(c, k)| (c.as_path(), k.as_path()))));
        // The world may not listen yet: try for a while.
        let mut tries = 0;
        let outsider = loop {
            match zenoh::open(intruder_config(endpoint, tls)).await {
                Ok(s) => break s,
                Err(e) if tries < 20 => {
                    tries += 1;
                    eprintln!("the outsider could not connect yet: {e}");
                    tokio::time::sleep(Duration::from_millis(250)).await;
                }
                Err(e) => panic!("the outsider could not connect: {e}"),
            }
        };
        let mut args = bus::ZenohArgs {
            connect: vec![endpoint.to_string()],
            listen: vec![],
            config: None,
            lease_ms: 1000,
            mode: bus::Mode::Peer,
            secure: impostor,
            identity: None,
        };
        if args.secure.is_none() {
            args.listen = vec!["tcp/127.0.0.1:0".into()];
        }
        let impostor = bus::open(
            &args.member(run, bus::secure::Identity::Agent(1)),
            &["tcp/127.0.0.1:0"],
            &[],
        )
        .await
        .unwrap();
        let witness = bus::open(
            &args.member(run, bus::secure::Identity::Agent(2)),
            &["tcp/127.0.0.1:0"],
            &[],
        )
        .await
        .unwrap();
        let (_w, mut witness_rx) = bus::subscribe(&witness, &keys::pattern::run(run)).await.unwrap();
        let (_o, mut outsider_rx) = bus::subscribe(&outsider, &keys::pattern::run(run)).await.unwrap();
        let (_i, mut impostor_rx) = bus::subscribe(&impostor, &keys::pattern::run(run)).await.unwrap();
        let _t1 = outsider
            .liveliness()
            .declare_token(keys::alive(run, keys::Role::Agent, 9))
            .await
            .unwrap();
        let _t2 = outsider
            .liveliness()
            .declare_token(keys::alive(run, keys::Role::World, 1))
            .await
            .unwrap();
        let fakes: Vec<(String, Vec<u8>)> = (1..=ITERATIONS)
            .flat_map(|iteration| {
                (0..POPULATION).map(move |particle| {
                    let best = ParticleBest {
                        iteration,
                        from: 0,
                        seq: 0,
                        epoch: 0,
                        particle,
                        position: vec![0.0; 24],
                        fitness: 0.9999,
                        evaluations: 1,
                    };
                    (keys::best(run, particle), encode(&best))
                })
            })
            .chain((0..ROBOTS as u16).filter(|_| forge_robots).map(|robot| {
                let blind = Observation {
                    tick: 0,
                    robot,
                    epoch: 1,
                    slot: None,
                    readings: [4000.0; 9],
                    wheel_speeds: [0.0; 2],
                    pausing: false,
                    records: Vec::new(),
                    joined: Vec::new(),
                    hears: Vec::new(),
                };
                (keys::observation(run, robot), encode(&blind))
            }))
            .collect();
        let mut seen = Seen::default();
        ready();
        let mut every = tokio::time::interval(Duration::from_millis(25));
        while !stop() {
            tokio::select! {
                _ = every.tick() => {
                    progress(&seen);
                    for (k, p) in &fakes {
                        let _ = outsider.put(k.clone(), p.clone()).await;
                        seen.sent += 1;
                    }
                    if !seen.outsider_tokens_seen {
                        let tokens = bus::tokens(&impostor, &keys::pattern::alive(run), Duration::from_millis(200))
                            .await
                            .unwrap_or_default();
                        seen.outsider_tokens_seen = tokens.iter().any(|t| {
                            t.ends_with("/alive/agent/9") || t.ends_with("/alive/world/1")
                        });
                    }
                }
                // (A session hears its own puts: those do not count.)
                Some((key, _)) = outsider_rx.recv() => {
                    if !fakes.iter().any(|(k, _)| *k == key) {
                        seen.outsider_heard += 1;
                    }
                }
                Some((key, bytes)) = witness_rx.recv() => {
                    if forged(run, &key, &bytes) {
                        seen.forgeries_arrived += 1;
                    }
                }
                Some((key, bytes)) = impostor_rx.recv() => {
                    seen.impostor_heard += 1;
                    if !forge_robots || key != keys::observation(run, 3) {
                        continue;
                    }
                    let Ok(obs) = decode::<Observation>(&bytes) else { continue };
                    let done = Command { tick: obs.tick, robot: 3, left: 0.25, right: -0.25, intent: Intent::Done , records: 0,};
                    let _ = impostor.put(keys::command(run, 3), encode(&done)).await;
                    let blind = Observation { readings: [4000.0; 9], ..obs };
                    let _ = impostor.put(keys::observation(run, 3), encode(&blind)).await;
                    seen.sent += 2;
                }
            }
        }
        seen
    })
}

/// Tries to open a session to `endpoint` with `config`; the error if it fails.
fn refused(config: zenoh::Config) -> Option<String> {
    runtime().block_on(async {
        match zenoh::open(config).await {
            Ok(s) => {
                // Opened: did it reach anyone?
                tokio::time::sleep(Duration::from_millis(500)).await;
                let peers: Vec<_> = s.info().peers_zid().await.collect();
                if peers.is_empty() {
                    Some("opened, but no peer accepted it".into())
                } else {
                    None
                }
            }
            Err(e) => Some(e.to_string()),
        }
    })
}

/// Not a test: the attackers of [`attacked_run`], in a process of their own
/// (as the knocks, see [`knock`]),
/// configured by `ATTACK` (JSON) and stopped when the file `ATTACK_STOP` exists.
/// Prints `ATTACK ready`, then `ATTACK seen {…}` as it goes and at the end.
#[test]
#[ignore = "run by `attacked_run` in a child process"]
fn attack_once() {
    let Ok(a) = std::env::var("ATTACK") else {
        return;
    };
    let a: Attack = serde_json::from_str(&a).unwrap();
    let stop = PathBuf::from(std::env::var("ATTACK_STOP").unwrap());
    let report = |seen: &Seen| println!("ATTACK seen {}", serde_json::to_string(seen).unwrap());
    let mut ticks = 0u64;
    let progress = |seen: &Seen| {
        ticks += 1;
        if ticks.is_multiple_of(20) {
            report(seen);
        }
    };
    let seen = attack(a, || println!("ATTACK ready"), progress, || stop.exists());
    report(&seen);
}

/// Not a test: one knock on a secured swarm's door, in a process of its own (see
/// [`knock`]), configured by `KNOCK_*` variables.
#[test]
#[ignore = "run by `knock` in a child process"]
fn knock_once() {
    let Ok(endpoint) = std::env::var("KNOCK_ENDPOINT") else {
        return;
    };
    let var = |k: &str| std::env::var(k).ok().map(PathBuf::from);
    let (ca, cert, key) = (var("KNOCK_CA"), var("KNOCK_CERT"), var("KNOCK_KEY"));
    let identity = cert.as_deref().zip(key.as_deref());
    let tls = ca.as_deref().map(|ca| (ca, identity));
    match refused(intruder_config(&endpoint, tls)) {
        Some(why) => println!("KNOCK refused: {why}"),
        None => println!("KNOCK admitted"),
    }
}

/// Knocks at `endpoint` from a child process (QUIC with `ca` trusted and the
/// identity shown, if given): why it was refused, or None if it got in. In its
/// own process because zenoh's TLS-over-TCP link (1.10.2, no longer built)
/// crashed the client whose handshake the server rejected (SIGILL in
/// `rustls::Error::clone`, from its concurrent read and write of one TLS
/// stream); over QUIC the process must end cleanly, refused.
fn knock(endpoint: &str, tls: Option<(&Path, Option<(&Path, &Path)>)>) -> Option<String> {
    let mut c = std::process::Command::new(std::env::current_exe().unwrap());
    c.args(["knock_once", "--exact", "--ignored", "--nocapture"])
        .env("KNOCK_ENDPOINT", endpoint)
        .stdin(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    if let Some((ca, identity)) = tls {
        c.env("KNOCK_CA", ca);
        if let Some((cert, key)) = identity {
            c.env("KNOCK_CERT", cert).env("KNOCK_KEY", key);
        }
    }
    let out = c.output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    if let Some(line) = text.lines().find(|l| l.starts_with("KNOCK ")) {
        return line.strip_prefix("KNOCK refused: ").map(str::to_string);
    }
    panic!(
        "the knocking process said nothing and ended with {}: a refused QUIC peer must end cleanly \
         ({text})",
        out.status
    );
}

/// Runs the attack during a run (secured with the certificate folder and CA if
/// given) and returns the run's summary, what the attackers saw, and the
/// world's `finished` event. The world's endpoint goes to `dir/endpoint`.
fn attacked_run(
    run: &str,
    dir: &Path,
    secure: Option<(&Path, &coordinator::certs::Ca)>,
) -> (serde_json::Value, Seen, serde_json::Value) {
    let certs_dir = secure.map(|(d, _)| d);
    let (world, endpoint) = start_world(run, dir, certs_dir);
    let mut procs = Procs(vec![world]);
    std::fs::write(dir.join("endpoint"), &endpoint).unwrap();
    let outsider = secure.map(|(d, ca)| {
        let now = time::OffsetDateTime::now_utc();
        let (cert, key) = ca
            .issue(
                "mallory",
                &["127.0.0.1".into()],
                now - Duration::from_secs(60),
                now + Duration::from_secs(3600),
            )
            .unwrap();
        let (c, k) = (d.join("mallory.pem"), d.join("mallory.key"));
        coordinator::certs::write_file(&c, &cert, 0o644).unwrap();
        coordinator::certs::write_file(&k, &key, 0o600).unwrap();
        (c, k)
    });
    let a = Attack {
        run: run.to_string(),
        endpoint: endpoint.clone(),
        ca: secure.map(|(d, _)| d.join("ca.pem")),
        outsider,
        impostor: secure.map(|(d, _)| d.to_path_buf()),
        forge_robots: true,
    };
    let stop = dir.join("stop-attack");
    let mut attacker = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["attack_once", "--exact", "--ignored", "--nocapture"])
        .env("ATTACK", serde_json::to_string(&a).unwrap())
        .env("ATTACK_STOP", &stop)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::fs::File::create(dir.join("attacker.log")).unwrap())
        .spawn()
        .unwrap();
    let (lines_tx, lines) = std::sync::mpsc::channel::<String>();
    let stdout = attacker.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = lines_tx.send(line);
        }
    });
    // The swarm starts once the attackers are in place, so they see all of it.
    loop {
        let line = lines
            .recv_timeout(Duration::from_secs(30))
            .expect("the attackers did not get ready");
        if line == "ATTACK ready" {
            break;
        }
    }
    procs.0.extend(start_swarm(run, dir, &endpoint, certs_dir));
    // The coordinator ends once the run is over; then the others leave.
    let status = procs.get("coordinator").wait(Duration::from_secs(150));
    std::fs::write(&stop, "").unwrap();
    let ended = wait(&mut attacker, Duration::from_secs(30)).expect("the attackers did not stop");
    reader.join().unwrap();
    let last = lines
        .try_iter()
        .filter_map(|l| l.strip_prefix("ATTACK seen ").map(str::to_string))
        .last()
        .expect("the attackers reported nothing");
    let seen: Seen = serde_json::from_str(&last).unwrap();
    // zenoh's TLS-over-TCP link crashed a client whose link failed while it
    // wrote (see `knock`); over QUIC the attackers end cleanly.
    assert!(
        ended.success(),
        "the attackers' process died ({ended}); their last report: {seen:?}"
    );
    assert!(
        status.success(),
        "the coordinator failed: {}",
        std::fs::read_to_string(dir.join("coordinator.log")).unwrap_or_default()
    );
    procs.finish(Duration::from_secs(60));
    let end = wait_for_event(&dir.join("world.out"), "finished", Duration::from_secs(1));
    (summary(&dir.join("out")), seen, end)
}

#[test]
fn a_secured_run_equals_the_local_one_while_intruders_try_every_way_in() {
    let dir = temp("secure");
    let (certs_dir, ca) = certs("sec", &dir);
    let local = local(ROBOTS, POPULATION, ITERATIONS, SPAN, &dir.join("local"));

    // Positive control: the same attack on a plain swarm gets in and changes the run.
    let plain_dir = dir.join("plain");
    std::fs::create_dir_all(&plain_dir).unwrap();
    let (plain, seen, _) = attacked_run("plain", &plain_dir, None);
    eprintln!("plain swarm: {seen:?}");
    assert!(seen.outsider_heard > 0, "{seen:?}");
    assert!(seen.outsider_tokens_seen, "{seen:?}");
    assert!(seen.forgeries_arrived > 0, "{seen:?}");
    assert_ne!(
        plain["best_weights"], local["best_weights"],
        "the forged bests did not change a plain run: the attack proves nothing"
    );

    let secured_dir = dir.join("secured");
    std::fs::create_dir_all(&secured_dir).unwrap();
    let run_dir = secured_dir.clone();
    // The doors that must stay shut, tried while the secured run goes on.
    let (other_ca_dir, _) = certs("sec", &dir.join("other-ca"));
    let now = time::OffsetDateTime::now_utc();
    let hour = Duration::from_secs(3600);
    let (cert, key) = ca
        .issue("agent-0", &["127.0.0.1".into()], now - 2 * hour, now - hour)
        .unwrap();
    let expired = (certs_dir.join("expired.pem"), certs_dir.join("expired.key"));
    coordinator::certs::write_file(&expired.0, &cert, 0o644).unwrap();
    coordinator::certs::write_file(&expired.1, &key, 0o600).unwrap();

    let (secured, seen, end) = std::thread::scope(|s| {
        let doors = s.spawn(|| {
            // Wait for the world to listen, then knock.
            wait_for_event(
                &run_dir.join("world.out"),
                "started",
                Duration::from_secs(60),
            );
            let endpoint = std::fs::read_to_string(run_dir.join("endpoint")).unwrap();
            let ca = certs_dir.join("ca.pem");
            let plain = endpoint.replace("quic/", "tcp/");
            let other = (
                other_ca_dir.join("agent-0.pem"),
                other_ca_dir.join("agent-0.key"),
            );
            [
                ("a plain TCP peer", knock(&plain, None)),
                (
                    "a QUIC peer with no certificate",
                    knock(&endpoint, Some((&ca, None))),
                ),
                (
                    "a peer whose certificate is from another CA",
                    knock(&endpoint, Some((&ca, Some((&other.0, &other.1))))),
                ),
                (
                    "a peer with an expired certificate",
                    knock(&endpoint, Some((&ca, Some((&expired.0, &expired.1))))),
                ),
            ]
        });
        let result = attacked_run("sec", &secured_dir, Some((&certs_dir, &ca)));
        let doors = doors.join().unwrap();
        for (who, why) in doors {
            let why = why.unwrap_or_else(|| panic!("{who} got into the secured swarm"));
            eprintln!("{who}: refused ({why})");
        }
        result
    });
    eprintln!("secured swarm: {seen:?}");
    // Nothing of the outsider reached anyone, nor anything of the run the outsider.
    assert!(seen.sent > 100, "{seen:?}");
    assert_eq!(seen.outsider_heard, 0, "{seen:?}");
    assert!(!seen.outsider_tokens_seen, "{seen:?}");
    assert_eq!(seen.forgeries_arrived, 0, "{seen:?}");
    // The impostor is a member (it hears the run) but cannot speak for robot 3.
    assert!(seen.impostor_heard > 0, "{seen:?}");
    for field in [
        "best_weights",
        "best_fitness",
        "final_fitness_mean",
        "evaluations",
        "messages",
    ] {
        assert_eq!(
            secured[field], local[field],
            "{field}: the attack changed the secured run"
        );
    }
    assert_eq!(
        std::fs::read_to_string(secured_dir.join("out/iterations.csv")).unwrap(),
        std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap()
    );
    // Denied messages never reach the processes: nothing to drop, no fault.
    assert_eq!(secured["dropped_messages"], 0, "{secured}");
    assert_eq!(end["dropped"], 0, "{end}");
    assert_eq!(secured["faults"].as_array().unwrap().len(), 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A record the bus loses in a secured asynchronous run (the hidden fault
/// injection `--lose-record`) is asked for again and answered through the
/// access control (an agent may serve bests and states): the run is the local
/// one bit for bit.
#[test]
fn a_record_lost_in_a_secured_asynchronous_run_is_fetched_through_the_access_control() {
    let dir = temp("secure-fetch");
    let (certs_dir, _) = certs("sf", &dir);
    let (world, endpoint) = start_world("sf", &dir, Some(&certs_dir));
    let mut procs = Procs(vec![world]);
    for i in 0..ROBOTS {
        let mut args = strings(&[
            "--run",
            "sf",
            "--id",
            &i.to_string(),
            "--connect",
            &endpoint,
            "--patience",
            "60",
        ]);
        args.extend(secure_flags(Some(&certs_dir)));
        if i == 1 {
            args.extend(strings(&["--lose-record", "2:3"]));
        }
        procs
            .0
            .push(spawn("robot-agent", &format!("agent-{i}"), &args, &dir));
    }
    let schedule = strings(&["--schedule", "asynchronous"]);
    let mut args = run_args(ROBOTS, POPULATION, 5, 2.0, &dir.join("out"));
    args.extend(schedule.iter().cloned());
    args.extend(zenoh_args("sf", &endpoint));
    args.extend(secure_flags(Some(&certs_dir)));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    procs.finish(Duration::from_secs(180));
    let log = std::fs::read_to_string(dir.join("agent-1.log")).unwrap();
    assert!(log.contains("--lose-record: dropped"), "{log}");
    assert!(log.contains("asking their publishers again"), "{log}");
    let z = summary(&dir.join("out"));
    let l = local_with(ROBOTS, POPULATION, 5, 2.0, &dir.join("local"), &schedule);
    assert_same_learning(&z, &l);
    assert!(
        z["faults"].as_array().unwrap().is_empty(),
        "nobody waited long enough to be declared dead: {}",
        z["faults"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

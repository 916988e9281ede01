//! The distributed system as users run it: the real `sim-world`, `robot-agent` and
//! `coordinator` binaries as separate processes over zenoh on loopback, on
//! ephemeral ports, each test bounded in time, every process's exit checked and
//! every child killed at the end (the harness is `e2e`'s library).

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use e2e::*;

/// Waits until the world whose stdout is `out` has started the run.
fn started(out: &Path) {
    wait_for_event(out, "started", Duration::from_secs(60));
}

#[test]
fn zenoh_and_the_local_driver_give_bit_identical_results() {
    let dir = temp("equal");
    let z = distributed("eq", 3, 7, 3, 3.0, &dir, |_, _| {});
    let l = local(3, 7, 3, 3.0, &dir.join("local"));
    assert_eq!(z["transport"], "zenoh");
    assert_eq!(z["best_weights"], l["best_weights"]);
    assert_eq!(z["best_fitness"], l["best_fitness"]);
    assert_eq!(z["final_fitness_mean"], l["final_fitness_mean"]);
    assert_eq!(z["evaluations"], l["evaluations"]);
    assert_eq!(z["faults"].as_array().unwrap().len(), 0);
    // The swarm messages mean the same in both: bests that reached a needing agent.
    assert_eq!(z["messages"], l["messages"]);
    assert!(z["messages"].as_u64().unwrap() > 0);
    let zi = std::fs::read_to_string(dir.join("out/iterations.csv")).unwrap();
    let li = std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap();
    assert_eq!(zi, li);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_asynchronous_run_over_zenoh_is_the_local_drivers_bit_for_bit() {
    // Robots that pause 0-1 s before each evaluation evaluate at their own pace,
    // each particle moving on its own: records count from the world tick after
    // they were published, whatever the bus's timing, so the run is the same.
    let dir = temp("async");
    let extra = strings(&[
        "--schedule",
        "asynchronous",
        "--max-lag",
        "1",
        "--pause",
        "0,1",
    ]);
    let (mut procs, endpoint) = swarm("async", 4, &dir);
    let mut args = run_args(4, 8, 5, 2.0, &dir.join("out"));
    args.extend(extra.iter().cloned());
    args.extend(zenoh_args("async", &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    procs.finish(Duration::from_secs(240));
    let z = summary(&dir.join("out"));
    let mut args = run_args(4, 8, 5, 2.0, &dir.join("local"));
    args.extend(extra);
    let status = Command::new(bin("coordinator"))
        .args(&args)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let l = summary(&dir.join("local"));
    assert_eq!(z["config"]["pso"]["schedule"], "asynchronous");
    for key in [
        "best_weights",
        "best_fitness",
        "final_fitness_mean",
        "evaluations",
        "messages",
    ] {
        assert_eq!(z[key], l[key], "{key}");
    }
    // The schedule itself: when learning ended, every robot's idle and pause
    // time, the staleness of every move.
    assert_eq!(z["schedule"], l["schedule"]);
    assert!(z["schedule"]["learning_s"].as_f64().unwrap() > 0.0);
    let zi = std::fs::read_to_string(dir.join("out/iterations.csv")).unwrap();
    let li = std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap();
    assert_eq!(zi, li);
    let _ = std::fs::remove_dir_all(&dir);
}

/// An asynchronous run with `extra` flags over zenoh (4 robots, Np 8, Ni 5,
/// te 2 s), then the same in the local driver: both summaries.
fn zenoh_and_local(run: &str, extra: &[String]) -> (serde_json::Value, serde_json::Value) {
    let dir = temp(run);
    let (mut procs, endpoint) = swarm(run, 4, &dir);
    let mut args = run_args(4, 8, 5, 2.0, &dir.join("out"));
    args.extend(extra.iter().cloned());
    args.extend(zenoh_args(run, &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    procs.finish(Duration::from_secs(240));
    let z = summary(&dir.join("out"));
    let l = local_with(4, 8, 5, 2.0, &dir.join("local"), extra);
    let zi = std::fs::read_to_string(dir.join("out/iterations.csv")).unwrap();
    let li = std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap();
    assert_eq!(zi, li, "{extra:?}");
    let _ = std::fs::remove_dir_all(&dir);
    (z, l)
}

#[test]
fn global_and_radio_range_runs_over_zenoh_are_the_local_drivers_bit_for_bit() {
    // The world is the radio: it tells each robot whom it hears at each tick,
    // and an agent takes a best into its swarm only if its robot heard the
    // sender at the tick it was published, whatever zenoh delivered.
    for extra in [
        strings(&["--topology", "global"]),
        strings(&["--schedule", "asynchronous", "--topology", "global"]),
        strings(&[
            "--schedule",
            "asynchronous",
            "--topology",
            "range",
            "--radio-range",
            "0.3",
            "--pause",
            "0,1",
        ]),
    ] {
        let (z, l) = zenoh_and_local("radio", &extra);
        for key in [
            "best_weights",
            "final_fitness_mean",
            "evaluations",
            "neighbourhood",
        ] {
            assert_eq!(z[key], l[key], "{key}, {extra:?}");
        }
        assert_eq!(z["faults"].as_array().unwrap().len(), 0, "{extra:?}");
        let n = &z["neighbourhood"];
        if !extra.contains(&"asynchronous".to_string()) {
            // The synchronous schedule: every move saw the whole swarm.
            assert_eq!(n["mean_size"].as_f64(), Some(8.0), "{n}");
            assert_eq!(z["messages"], l["messages"]);
            continue;
        }
        // In the asynchronous schedule the world counts the records: the
        // schedule itself is the same too, tick for tick.
        assert_eq!(z["schedule"], l["schedule"], "{extra:?}");
        let (sent, delivered) = (
            n["records_sent"].as_u64().unwrap(),
            n["records_delivered"].as_u64().unwrap(),
        );
        if extra.contains(&"range".to_string()) {
            assert!(0 < delivered && delivered < sent, "{n}");
            assert_eq!(z["config"]["pso"]["radio_range_m"], 0.3);
        } else {
            assert_eq!(delivered, sent, "{n}");
            // Every particle, less those that had no record yet at the first moves.
            let size = n["mean_size"].as_f64().unwrap();
            assert!(6.0 < size && size <= 8.0, "{n}");
        }
    }
}

#[test]
fn a_sigkilled_agent_in_a_radio_range_run_leaves_no_particle_behind() {
    let dir = temp("radiokill");
    let (mut procs, endpoint) = swarm("radiokill", 4, &dir);
    let mut args = run_args(4, 8, 6, 2.0, &dir.join("out"));
    args.extend(strings(&[
        "--schedule",
        "asynchronous",
        "--topology",
        "range",
        "--radio-range",
        "0.3",
    ]));
    args.extend(zenoh_args("radiokill", &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    // At once: this run lasts under a second of wall time here, so a kill
    // after a fixed wait can come after its end (and CI once saw that).
    started(&procs.get("world").out);
    procs.get("agent-2").kill();
    procs.finish(Duration::from_secs(240));
    let z = summary(&dir.join("out"));
    let faults = z["faults"].as_array().unwrap();
    assert!(
        faults
            .iter()
            .any(|f| f["who"] == "agent/2" && f["kind"] == "agent_lost"),
        "{faults:?}"
    );
    assert_eq!(held(&z), (0..8).collect::<Vec<u64>>(), "{}", z["holders"]);
    assert_eq!(z["final_values"], 3 * 3, "three robots ran the final test");
    let n = &z["neighbourhood"];
    assert_eq!(n["topology"], "range");
    assert!(
        n["records_delivered"].as_u64() < n["records_sent"].as_u64(),
        "{n}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_best_forged_in_the_name_of_a_robot_out_of_radio_range_never_enters_a_swarm() {
    // A radio of range 0: no robot hears another, so each swarm moves on its
    // own robot's particles only. A peer floods the bus with a best in robot
    // 1's name (its first record's number: the gate takes it if it comes after
    // the real one), for particle 2, with a fitness no controller reaches. Had
    // any swarm taken it, its particles would have moved towards it and the
    // run would not be the local driver's.
    let extra = strings(&[
        "--schedule",
        "asynchronous",
        "--topology",
        "range",
        "--radio-range",
        "0",
    ]);
    let dir = temp("forged");
    let (mut procs, endpoint) = swarm("forged", 4, &dir);
    let mut args = run_args(4, 8, 5, 2.0, &dir.join("out"));
    args.extend(extra.iter().cloned());
    args.extend(zenoh_args("forged", &endpoint));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (flag, at) = (stop.clone(), endpoint.clone());
    let forger = std::thread::spawn(move || forge_bests("forged", &at, &flag));
    std::thread::sleep(Duration::from_millis(500));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    procs.finish(Duration::from_secs(240));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = forger.join().unwrap();
    assert!(sent > 100, "the forger sent only {sent}");
    let z = summary(&dir.join("out"));
    let l = local_with(4, 8, 5, 2.0, &dir.join("local"), &extra);
    for key in [
        "best_weights",
        "final_fitness_mean",
        "evaluations",
        "neighbourhood",
    ] {
        assert_eq!(z[key], l[key], "{key}");
    }
    assert_eq!(z["neighbourhood"]["records_delivered"], 0);
    assert!(
        z["best_fitness"].as_f64().unwrap() < 1.0,
        "{}",
        z["best_fitness"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A plain zenoh peer (no certificate) connected to `endpoint`: an outsider.
async fn plain_peer(endpoint: &str) -> bus::zenoh::Session {
    let args = bus::ZenohArgs {
        connect: vec![endpoint.to_string()],
        listen: vec!["tcp/127.0.0.1:0".into()],
        config: None,
        lease_ms: 1000,
        mode: bus::Mode::Peer,
        secure: None,
        identity: None,
    };
    bus::open(&args, &[], &[]).await.unwrap()
}

/// Publishes a best in robot 1's name (record 1, particle 2, fitness 1e6)
/// every 2 ms until told to stop; returns how many it sent.
fn forge_bests(run: &str, endpoint: &str, stop: &std::sync::atomic::AtomicBool) -> u64 {
    use protocol::*;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let session = plain_peer(endpoint).await;
        let forged = encode(&ParticleBest {
            iteration: 1,
            from: 1,
            seq: 1,
            epoch: 0,
            particle: 2,
            position: vec![5.0; 24],
            fitness: 1e6,
            evaluations: 1,
        });
        let mut sent = 0;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) && sent < 200_000 {
            let _ = session.put(keys::best(run, 2), forged.clone()).await;
            sent += 1;
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        sent
    })
}

#[test]
fn killing_three_of_eight_agents_still_ends_in_a_summary_with_the_faults() {
    let dir = temp("kill");
    let z = distributed("kill", 8, 16, 10, 4.0, &dir, |procs, _| {
        // Once the run has started, SIGKILL agents 1, 4 and 6 at different moments.
        started(&procs.get("world").out);
        for agent in [1usize, 4, 6] {
            std::thread::sleep(Duration::from_millis(700));
            procs.get(&format!("agent-{agent}")).kill();
        }
    });
    let faults = z["faults"].as_array().unwrap();
    let who: Vec<&str> = faults.iter().map(|f| f["who"].as_str().unwrap()).collect();
    assert_eq!(who, ["agent/1", "agent/4", "agent/6"], "{faults:?}");
    for f in faults {
        assert_eq!(f["kind"], "agent_lost", "{f}");
        let what = f["what"].as_str().unwrap();
        assert!(what.contains("adopted by agent"), "{what}");
        assert!(f["iteration"].as_u64().unwrap() >= 1);
    }
    // The five survivors hold the whole population, each particle once.
    assert_eq!(
        z["holders"].as_object().unwrap().len(),
        5,
        "{}",
        z["holders"]
    );
    assert_eq!(held(&z), (0..16).collect::<Vec<u64>>(), "{}", z["holders"]);
    // Five robots ran the final test; learning used every evaluation.
    assert_eq!(z["final_values"], 3 * 5);
    assert_eq!(z["evaluations"], 16 * 10 * 2);
    assert_eq!(z["best_weights"].as_array().unwrap().len(), 24);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `coordinator attach` of run `run` through `endpoint` into `out`, quiet,
/// with `extra` flags.
fn attach_args(run: &str, endpoint: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let out = out.display().to_string();
    let mut v = strings(&[
        "attach",
        "-q",
        "--run",
        run,
        "--connect",
        endpoint,
        "--out",
        &out,
    ]);
    v.extend(strings(extra));
    v
}

/// Starts a run of `robots` agents (Np `population`, Ni 12, te 4 s), calls
/// `before` once the world has started, SIGKILLs the coordinator, and collects
/// the run with `coordinator attach`; returns the swarm and the summary.
fn kill_the_coordinator_and_attach(
    run: &str,
    robots: usize,
    population: u32,
    dir: &Path,
    before: impl FnOnce(&mut Procs, &str),
) -> serde_json::Value {
    let (mut procs, endpoint) = swarm(run, robots, dir);
    let mut args = run_args(robots, population, 12, 4.0, &dir.join("first"));
    args.extend(zenoh_args(run, &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, dir));
    started(&procs.get("world").out);
    before(&mut procs, &endpoint);
    std::thread::sleep(Duration::from_millis(700));
    procs.get("coordinator").kill();
    // Learning goes on; a new coordinator picks the run up from the agents.
    let out = dir.join("out");
    procs.0.push(spawn(
        "coordinator",
        "attach",
        &attach_args(run, &endpoint, &out, &[]),
        dir,
    ));
    procs.finish(Duration::from_secs(240));
    assert!(!dir.join("first/summary.json").exists());
    summary(&out)
}

#[test]
fn a_killed_coordinator_stops_no_learning_and_attach_collects_the_same_result() {
    let dir = temp("attach");
    let z = kill_the_coordinator_and_attach("attach", 3, 7, &dir, |_, _| {});
    let l = local(3, 7, 12, 4.0, &dir.join("local"));
    assert_eq!(z["best_weights"], l["best_weights"]);
    assert_eq!(z["best_fitness"], l["best_fitness"]);
    assert_eq!(z["final_fitness_mean"], l["final_fitness_mean"]);
    assert_eq!(z["evaluations"], l["evaluations"]);
    let zi = std::fs::read_to_string(dir.join("out/iterations.csv")).unwrap();
    let li = std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap();
    assert_eq!(
        zi, li,
        "every iteration is in the attached coordinator's table"
    );
    let faults = z["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0]["who"], "coordinator/0");
    assert_eq!(faults[0]["kind"], "reattached");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn attach_after_an_agent_and_the_world_died_still_counts_every_evaluation_and_fault() {
    let dir = temp("attach-kill");
    let z = kill_the_coordinator_and_attach("attachkill", 4, 8, &dir, |procs, ep| {
        std::thread::sleep(Duration::from_millis(700));
        procs.get("agent-1").kill();
        std::thread::sleep(Duration::from_millis(500));
        procs.get("world").kill(); // restarted on the same port
        std::thread::sleep(Duration::from_millis(300));
        procs.0.push(world("attachkill", ep, "world-2", &dir));
        let e = wait_for_event(&dir.join("world-2.out"), "started", Duration::from_secs(30));
        assert_eq!(e["restart"], true, "{e}");
    });
    // The dead agent's reports reached the attached coordinator through the others.
    assert_eq!(z["evaluations"], 8 * 12 * 2);
    let rows = std::fs::read_to_string(dir.join("out/iterations.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + 12, "{rows}");
    assert_eq!(held(&z), (0..8).collect::<Vec<u64>>(), "{}", z["holders"]);
    let faults = z["faults"].as_array().unwrap();
    let who: Vec<&str> = faults.iter().map(|f| f["who"].as_str().unwrap()).collect();
    // The world's outage, seen by the first coordinator only, came from the agents.
    assert_eq!(who, ["world/0", "coordinator/0", "agent/1"], "{faults:?}");
    let kinds: Vec<&str> = faults.iter().map(|f| f["kind"].as_str().unwrap()).collect();
    assert_eq!(
        kinds,
        ["world_back", "reattached", "agent_lost"],
        "{faults:?}"
    );
    let what = faults[2]["what"].as_str().unwrap();
    assert!(
        what.contains("particles [2, 3] adopted by agent 2"),
        "{what}"
    );
    assert!(faults[2]["iteration"].as_u64().unwrap() >= 1);
    assert_eq!(z["final_values"], 3 * 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_hung_agent_is_declared_dead_after_its_lease_and_leaves_when_it_wakes() {
    let dir = temp("hung");
    let z = distributed("hung", 4, 8, 12, 4.0, &dir, |procs, _| {
        started(&procs.get("world").out);
        std::thread::sleep(Duration::from_millis(700));
        let agent = procs.get("agent-2");
        agent.expect = Expect::Anything;
        let pid = agent.pid().to_string();
        let signal = |s: &str| {
            assert!(Command::new("kill")
                .args([s, &pid])
                .status()
                .unwrap()
                .success())
        };
        signal("-STOP");
        std::thread::sleep(Duration::from_millis(3000));
        signal("-CONT");
        let status = agent.wait(Duration::from_secs(30));
        assert!(
            !status.success(),
            "the woken agent should leave with an error"
        );
    });
    let left = wait_for_event(&dir.join("agent-2.out"), "left", Duration::from_secs(1));
    assert_eq!(left["ok"], false, "{left}");
    assert!(
        left["reason"]
            .as_str()
            .unwrap()
            .contains("longer than its lease"),
        "{left}"
    );
    let faults = z["faults"].as_array().unwrap();
    let who: Vec<&str> = faults.iter().map(|f| f["who"].as_str().unwrap()).collect();
    assert_eq!(who, ["agent/2"], "{faults:?}");
    assert_eq!(faults[0]["kind"], "agent_lost", "{faults:?}");
    assert_eq!(z["evaluations"], 8 * 12 * 2);
    assert_eq!(held(&z), (0..8).collect::<Vec<u64>>(), "{}", z["holders"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_world_restarted_resumes_the_run_and_changes_nothing() {
    let dir = temp("world");
    let z = distributed("world", 3, 7, 12, 4.0, &dir, |procs, endpoint| {
        started(&procs.get("world").out);
        std::thread::sleep(Duration::from_millis(1000));
        procs.get("world").kill();
        std::thread::sleep(Duration::from_millis(500));
        procs.0.push(world("world", endpoint, "world-2", &dir));
    });
    let resumed = wait_for_event(&dir.join("world-2.out"), "started", Duration::from_secs(1));
    assert_eq!(resumed["restart"], true, "{resumed}");
    let end = wait_for_event(&dir.join("world-2.out"), "finished", Duration::from_secs(1));
    assert_eq!(end["restart"], true, "{end}");
    let faults = z["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0]["who"], "world/0");
    assert_eq!(faults[0]["kind"], "world_back", "{faults:?}");
    // Every slot is placed from its own seed, so the evaluations redone in the
    // restarted world are those the first would have run.
    let l = local(3, 7, 12, 4.0, &dir.join("local"));
    assert_eq!(z["evaluations"], l["evaluations"]);
    assert_eq!(z["final_values"], l["final_values"]);
    assert_eq!(z["best_weights"], l["best_weights"]);
    assert_eq!(z["final_fitness_mean"], l["final_fitness_mean"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A killed world that nobody restarts: the agents pause and wait for it,
/// and the run would wait for ever. The coordinator ends it once no report
/// came for `--stall-after` seconds, with an error that says what it waited
/// for, also in OUT/stalled.json and in OUT/summary.json (`"outcome":
/// "stalled"`), with the iterations done in OUT/iterations.csv.
#[test]
fn a_run_whose_world_never_comes_back_ends_as_a_stall_that_says_what_it_waited_for() {
    let dir = temp("stall");
    let (mut procs, endpoint) = swarm("stall", 3, &dir);
    let out = dir.join("out");
    let mut args = run_args(3, 6, 20, 2.0, &out);
    args.extend(zenoh_args("stall", &endpoint));
    args.extend(strings(&["--stall-after", "4"]));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    started(&procs.get("world").out);
    std::thread::sleep(Duration::from_millis(1500));
    procs.get("world").kill();
    let t0 = std::time::Instant::now();
    let status = procs.get("coordinator").wait(Duration::from_secs(60));
    let waited = t0.elapsed();
    assert!(!status.success(), "{status}");
    let log = std::fs::read_to_string(dir.join("coordinator.log")).unwrap();
    assert!(log.contains("no progress for"), "{log}");
    assert!(log.contains("the world is gone"), "{log}");
    let stalled: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stalled.json")).unwrap()).unwrap();
    assert_eq!(stalled["world_up"], false, "{stalled}");
    assert_eq!(
        stalled["waiting_for"],
        serde_json::json!([0, 1, 2]),
        "{stalled}"
    );
    assert!(stalled["iteration"].as_u64().unwrap() >= 1, "{stalled}");
    assert!(stalled["waited_s"].as_f64().unwrap() >= 4.0, "{stalled}");
    // The summary says so, with how far learning came.
    let z: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(z["outcome"], "stalled", "{z}");
    assert_eq!(z["stall"]["waiting_for"], stalled["waiting_for"], "{z}");
    assert_eq!(z["config"]["robots"], 3, "{z}");
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(
        csv.lines().count() as u64 - 1,
        z["iterations_completed"].as_u64().unwrap(),
        "{csv}"
    );
    assert_eq!(
        z["iterations_completed"].as_u64().unwrap() + 1,
        stalled["iteration"].as_u64().unwrap(),
        "{z}"
    );
    // It ended after the bound, not long after.
    assert!(waited < Duration::from_secs(30), "{waited:?}");
    for p in &mut procs.0 {
        p.kill();
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same stall seen by a coordinator attached after the first one died:
/// it writes the same files where `--out` says.
#[test]
fn an_attached_coordinator_ends_a_stall_too_and_writes_it_down() {
    let dir = temp("attach-stall");
    let (mut procs, endpoint) = swarm("attachstall", 3, &dir);
    let mut args = run_args(3, 6, 200, 4.0, &dir.join("first"));
    args.extend(zenoh_args("attachstall", &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    started(&procs.get("world").out);
    std::thread::sleep(Duration::from_millis(1000));
    procs.get("coordinator").kill();
    let out = dir.join("out");
    let attach = attach_args("attachstall", &endpoint, &out, &["--stall-after", "4"]);
    procs.0.push(spawn("coordinator", "attach", &attach, &dir));
    // Once it has the run (it reaches the agents through the world), the
    // world dies and nobody restarts it.
    let log = dir.join("attach.log");
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while !std::fs::read_to_string(&log)
        .unwrap_or_default()
        .contains("attached")
    {
        assert!(
            std::time::Instant::now() < deadline,
            "attach never attached"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    procs.get("world").kill();
    let status = procs.get("attach").wait(Duration::from_secs(60));
    assert!(!status.success(), "{status}");
    let log = std::fs::read_to_string(&log).unwrap();
    assert!(log.contains("no progress for"), "{log}");
    let stalled: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stalled.json")).unwrap()).unwrap();
    assert_eq!(stalled["world_up"], false, "{stalled}");
    let z: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(z["outcome"], "stalled", "{z}");
    assert_eq!(z["config"]["robots"], 3, "{z}");
    assert!(out.join("iterations.csv").exists());
    for p in &mut procs.0 {
        p.kill();
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_hostile_peer_changes_nothing_and_its_messages_are_counted() {
    let dir = temp("hostile");
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut hostile: Option<std::thread::JoinHandle<u64>> = None;
    let flag = stop.clone();
    let z = distributed("hostile", 3, 7, 3, 3.0, &dir, |_, endpoint| {
        let endpoint = endpoint.to_string();
        hostile = Some(std::thread::spawn(move || {
            attack("hostile", &endpoint, &flag)
        }));
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = hostile.unwrap().join().unwrap();
    assert!(sent > 50, "the hostile peer sent only {sent} messages");
    let l = local(3, 7, 3, 3.0, &dir.join("local"));
    assert_eq!(
        z["best_weights"], l["best_weights"],
        "the attack changed the run"
    );
    assert_eq!(z["final_fitness_mean"], l["final_fitness_mean"]);
    assert!(
        z["dropped_messages"].as_u64().unwrap() > 0,
        "no drop was counted"
    );
    let end = wait_for_event(&dir.join("world.out"), "finished", Duration::from_secs(1));
    assert!(end["dropped"].as_u64().unwrap() > 0, "{end}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Publishes garbage and well-formed but invalid messages on every key of the run
/// until told to stop; returns how many it sent.
fn attack(run: &str, endpoint: &str, stop: &std::sync::atomic::AtomicBool) -> u64 {
    use protocol::*;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let session = plain_peer(endpoint).await;
        let best = |iteration, particle, dims, fitness| ParticleBest {
            iteration,
            from: 0,
            seq: 0,
            epoch: 0,
            particle,
            position: vec![0.5; dims],
            fitness,
            evaluations: 1,
        };
        let mut wrong_version = encode(&best(1, 0, 24, 0.5));
        wrong_version[0] ^= 0x7f;
        let good = encode(&best(1, 0, 24, 0.5));
        let payloads: Vec<(String, Vec<u8>)> = vec![
            (keys::best(run, 0), vec![0xde, 0xad, 0xbe, 0xef]),
            (keys::best(run, 1), wrong_version),
            (keys::best(run, 2), good[..good.len() - 4].to_vec()),
            (keys::best(run, 3), encode(&best(1, 3, 24, f64::NAN))),
            (keys::best(run, 4), encode(&best(1, 4, 24, f64::INFINITY))),
            (keys::best(run, 5), encode(&best(1, 5, 25, 0.5))),
            (keys::best(run, 6), encode(&best(1, 700, 24, 0.5))),
            (keys::best(run, 0), encode(&best(900_000, 0, 24, 0.5))),
            (keys::state(run, 1), vec![1, 0, 9, 9, 9]),
            (keys::report(run, 0), vec![1, 0, 255]),
            (keys::final_report(run, 0), vec![1, 0]),
            (keys::collected(run), vec![1, 0, 200]),
            (
                keys::collected(run),
                encode(&Collected { robots: vec![500] }),
            ),
            (
                keys::observation(run, 0),
                encode(&Observation {
                    tick: 3,
                    robot: 0,
                    epoch: 1,
                    slot: None,
                    readings: [f64::NAN; 9],
                    wheel_speeds: [0.0; 2],
                    pausing: false,
                    records: Vec::new(),
                    joined: Vec::new(),
                    hears: Vec::new(),
                }),
            ),
            (
                keys::observation(run, 0),
                encode(&Observation {
                    tick: 3,
                    robot: 0,
                    epoch: 1,
                    slot: None,
                    readings: [7.0; 9],
                    wheel_speeds: [f64::NAN, 0.0],
                    pausing: false,
                    records: Vec::new(),
                    joined: Vec::new(),
                    hears: Vec::new(),
                }),
            ),
            (
                keys::observation(run, 1),
                encode(&Observation {
                    tick: 3,
                    robot: 1,
                    epoch: 1,
                    slot: None,
                    readings: [7.0; 9],
                    wheel_speeds: [0.1, 9.0],
                    pausing: false,
                    records: Vec::new(),
                    joined: Vec::new(),
                    hears: Vec::new(),
                }),
            ),
            (
                keys::observation(run, 1),
                encode(&Observation {
                    tick: 3,
                    robot: 99,
                    epoch: 1,
                    slot: None,
                    readings: [7.0; 9],
                    wheel_speeds: [0.0; 2],
                    pausing: false,
                    records: Vec::new(),
                    joined: Vec::new(),
                    hears: Vec::new(),
                }),
            ),
            (
                keys::command(run, 2),
                encode(&Command {
                    tick: 0,
                    robot: 2,
                    left: f64::NAN,
                    right: 0.0,
                    intent: Intent::Drive,
                    records: 0,
                }),
            ),
            (
                keys::command(run, 0),
                encode(&Command {
                    tick: 0,
                    robot: 77,
                    left: 0.0,
                    right: 0.0,
                    intent: Intent::Place(SlotId {
                        iteration: 1,
                        slot: 0,
                    }),
                    records: 0,
                }),
            ),
            (keys::command(run, 1), vec![]),
        ];
        // Well-formed messages that speak for another robot on a robot's own key:
        // whenever robot 1 gets an observation, say Done (and spin) for it on robot
        // 0's command key, and send robot 1's agent a blind robot's readings on
        // robot 0's observation key. Before the world checked the key against the
        // payload, the forged Done raced the real command and could win.
        let (_sub, mut seen) = bus::subscribe(&session, &keys::observation(run, 1))
            .await
            .unwrap();
        let mut garbage = tokio::time::interval(Duration::from_millis(20));
        let mut sent = 0;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) && sent < 200_000 {
            tokio::select! {
                _ = garbage.tick() => {
                    for (k, p) in &payloads {
                        let _ = session.put(k.clone(), p.clone()).await;
                        sent += 1;
                    }
                }
                Some((_, bytes)) = seen.recv() => {
                    let Ok(obs) = decode::<Observation>(&bytes) else { continue };
                    let forged = Command { tick: obs.tick, robot: 1, left: 0.25, right: -0.25, intent: Intent::Done , records: 0,};
                    let _ = session.put(keys::command(run, 0), encode(&forged)).await;
                    let blind = Observation { robot: 1, readings: [4000.0; 9], ..obs };
                    let _ = session.put(keys::observation(run, 0), encode(&blind)).await;
                    sent += 2;
                }
            }
        }
        sent
    })
}

/// A smoke test: the benchmark runs and prints its shape; speed is never asserted.
#[test]
fn smoke_bench_lockstep_measures_the_floor_and_the_real_system() {
    let dir = temp("bench");
    let out = Command::new(bin("coordinator"))
        .args([
            "bench-lockstep",
            "--robots",
            "2",
            "--floor-ticks",
            "300",
            "--iterations",
            "1",
            "--eval-span",
            "1",
            "--json",
            "--logs",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let row = &rows[0];
    assert_eq!(row["robots"], 2);
    // 1 iteration × 2 slots × (Nre + 1) × (1 s / 32 ms + the placing tick), plus the final test.
    assert!(row["real_ticks"].as_u64().unwrap() >= 4 * 32, "{row}");
    for k in ["floor_ticks_per_s", "real_ticks_per_s", "ratio"] {
        assert!(row[k].as_f64().unwrap() > 0.0, "{k}: {row}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_swarm_of_clients_through_a_router_equals_the_local_driver() {
    let dir = temp("router");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    // Started as every other process (with few zenoh threads): the router
    // takes zenoh's own pools anyway.
    let mut procs = Procs(vec![spawn(
        "coordinator",
        "router",
        &strings(&["router", "--listen", &endpoint]),
        &dir,
    )]);
    procs.0[0].expect = e2e::Expect::Anything;
    wait_for_event(&dir.join("router.out"), "routing", Duration::from_secs(30));
    let client = |extra: &[&str]| {
        let mut v = strings(extra);
        v.extend(strings(&[
            "--mode",
            "client",
            "--connect",
            &endpoint,
            "--patience",
            "60",
        ]));
        v
    };
    procs.0.push(spawn(
        "sim-world",
        "world",
        &client(&["--run", "via"]),
        &dir,
    ));
    for i in 0..4 {
        let id = i.to_string();
        procs.0.push(spawn(
            "robot-agent",
            &format!("agent-{i}"),
            &client(&["--run", "via", "--id", &id]),
            &dir,
        ));
    }
    let out = dir.join("out");
    let mut args = e2e::run_args(4, 8, 3, 2.0, &out);
    args.extend(client(&["--transport", "zenoh", "--run", "via"]));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    // Everyone but the router ends by itself.
    let router = procs.0.remove(0);
    procs.finish(Duration::from_secs(180));
    let z = summary(&out);
    let l = local(4, 8, 3, 2.0, &dir.join("local"));
    assert_eq!(z["best_weights"], l["best_weights"]);
    assert_eq!(z["best_fitness"], l["best_fitness"]);
    assert_eq!(z["final_fitness_mean"], l["final_fitness_mean"]);
    assert_eq!(z["faults"].as_array().unwrap().len(), 0);
    let zi = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    let li = std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap();
    assert_eq!(zi, li);
    drop(Procs(vec![router]));
    let _ = std::fs::remove_dir_all(&dir);
}

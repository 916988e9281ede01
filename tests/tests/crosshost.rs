//! A secured swarm across three "hosts": Linux network namespaces joined by veth
//! links, routed through the first (root and `ip netns` needed; skipped with the
//! reason printed otherwise).
//!
//! ```text
//!   hub  (world, coordinator)   10.77.1.1 ── veth ── 10.77.1.2  left  (agents 0–3)
//!                               10.77.2.1 ── veth ── 10.77.2.2  right (agents 4–7)
//! ```
//!
//! The world is paced to the wall clock (`--realtime`), as on robots. Mid-run the
//! hub's link to the right host is cut for longer than the lease, then restored.
//! What the design says happens, and what this checks: the world, the coordinator
//! and the left agents see agents 4–7 lost within about a lease, the left agents
//! adopt their particles and go on; the right agents see the world lost and pause
//! (they also adopt the left agents' particles, but cannot evaluate them without a
//! world). When the link is back, the world has declared them dead and sends them
//! nothing, so after `abandoned` (10 s) they leave with that error: their
//! duplicates die with them, the coordinator notes each as `dead_reappeared`
//! and ignores it, and the run ends with every particle held once and every
//! evaluation counted.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use e2e::*;

/// The namespaces of this test, deleted (with their links) on drop.
struct Net {
    names: [String; 3],
    /// The hub's end of the link to the right host.
    right_link: String,
    /// The left host's end of its link to the hub.
    left_link: String,
}

impl Net {
    fn hub(&self) -> &str {
        &self.names[0]
    }
    fn left(&self) -> &str {
        &self.names[1]
    }
    fn right(&self) -> &str {
        &self.names[2]
    }

    /// Builds the three namespaces, or says why it cannot.
    fn build() -> Result<Net, String> {
        let id = std::process::id() % 100_000;
        let names = [format!("sw{id}h"), format!("sw{id}l"), format!("sw{id}r")];
        let net = Net {
            right_link: format!("sw{id}h2"),
            left_link: format!("sw{id}s1"),
            names: names.clone(),
        };
        for n in &names {
            ip(&["netns", "add", n])?;
        }
        let [hub, left, right] = &names;
        for (k, side, hub_addr, side_addr) in [
            (1, left, "10.77.1.1/24", "10.77.1.2/24"),
            (2, right, "10.77.2.1/24", "10.77.2.2/24"),
        ] {
            let (h, s) = (format!("sw{id}h{k}"), format!("sw{id}s{k}"));
            ip(&["link", "add", &h, "type", "veth", "peer", "name", &s])?;
            ip(&["link", "set", &h, "netns", hub])?;
            ip(&["link", "set", &s, "netns", side])?;
            ip(&["-n", hub, "addr", "add", hub_addr, "dev", &h])?;
            ip(&["-n", side, "addr", "add", side_addr, "dev", &s])?;
            ip(&["-n", hub, "link", "set", &h, "up"])?;
            ip(&["-n", side, "link", "set", &s, "up"])?;
            let gw = hub_addr.trim_end_matches("/24");
            ip(&["-n", side, "route", "add", "default", "via", gw])?;
        }
        for n in &names {
            ip(&["-n", n, "link", "set", "lo", "up"])?;
        }
        run(
            "ip",
            &[
                "netns",
                "exec",
                hub,
                "sh",
                "-c",
                "echo 1 > /proc/sys/net/ipv4/ip_forward",
            ],
        )?;
        Ok(net)
    }

    fn set_right_link(&self, up: bool) {
        ip(&[
            "-n",
            self.hub(),
            "link",
            "set",
            &self.right_link,
            if up { "up" } else { "down" },
        ])
        .unwrap();
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = ip(&["netns", "del", n]);
        }
    }
}

fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let out = Command::new(program)
        .args(args)
        .output()
        .map_err(|e| format!("{program}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`{program} {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

fn ip(args: &[&str]) -> Result<(), String> {
    run("ip", args)
}

/// Whether `netem` (delay and loss) can be added in namespace `ns`.
fn netem(ns: &str, dev: &str) -> Result<(), String> {
    run(
        "ip",
        &[
            "netns", "exec", ns, "tc", "qdisc", "add", "dev", dev, "root", "netem", "delay",
            "20ms", "5ms", "loss", "1%",
        ],
    )
}

/// Waits until `log` contains `text`; the time it took.
fn wait_for_line(log: &Path, text: &str, limit: Duration) -> Duration {
    let start = Instant::now();
    loop {
        if std::fs::read_to_string(log)
            .unwrap_or_default()
            .contains(text)
        {
            return start.elapsed();
        }
        assert!(
            start.elapsed() < limit,
            "no `{text}` in {} within {limit:?}",
            log.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_secured_swarm_across_three_hosts_heals_when_a_link_is_cut_and_ends_with_every_evaluation() {
    let net = match Net::build() {
        Ok(n) => n,
        Err(why) => {
            eprintln!("SKIPPED: network namespaces cannot be made here ({why}); run as root with iproute2");
            return;
        }
    };
    let dir = temp("crosshost");
    let run_name = "xhost";
    let (robots, population, iterations, span) = (8usize, 8u32, 4u32, 1.0f64);
    // Certificates naming every address a peer dials.
    let certs = dir.join("certs");
    let mut args = strings(&["certs", "--run", run_name, "--robots", "8", "--out"]);
    args.push(certs.display().to_string());
    for a in ["10.77.1.1", "10.77.2.1", "10.77.1.2", "10.77.2.2"] {
        args.push("--san".into());
        args.push(a.into());
    }
    let status = Command::new(bin("coordinator"))
        .args(&args)
        .status()
        .unwrap();
    assert!(status.success());
    let secure = strings(&["--secure", certs.to_str().unwrap()]);
    let with = |mut v: Vec<String>| {
        v.extend(secure.iter().cloned());
        v
    };
    match netem(net.left(), &net.left_link) {
        Ok(()) => eprintln!("netem: 20 ms ± 5 ms delay and 1 % loss on the left host's link"),
        Err(why) => eprintln!("netem SKIPPED (no delay or loss added): {why}"),
    }

    let mut procs = Procs(vec![spawn_in(
        Some(net.hub()),
        "sim-world",
        "world",
        &with(strings(&[
            "--run",
            run_name,
            "--listen",
            "quic/0.0.0.0:7447",
            "--realtime",
            "--patience",
            "60",
        ])),
        &dir,
    )]);
    for i in 0..robots {
        let (ns, world, me) = if i < 4 {
            (net.left(), "10.77.1.1", "10.77.1.2")
        } else {
            (net.right(), "10.77.2.1", "10.77.2.2")
        };
        procs.0.push(spawn_in(
            Some(ns),
            "robot-agent",
            &format!("agent-{i}"),
            &with(strings(&[
                "--run",
                run_name,
                "--id",
                &i.to_string(),
                "--connect",
                &format!("quic/{world}:7447"),
                "--listen",
                &format!("quic/{me}:0"),
                "--patience",
                "60",
            ])),
            &dir,
        ));
    }
    let out = dir.join("out");
    let mut args = run_args(robots, population, iterations, span, &out);
    args.extend(strings(&[
        "--transport",
        "zenoh",
        "--run",
        run_name,
        "--connect",
        "quic/127.0.0.1:7447",
        "--listen",
        "quic/0.0.0.0:0",
        "--patience",
        "60",
    ]));
    procs.0.push(spawn_in(
        Some(net.hub()),
        "coordinator",
        "coordinator",
        &with(args),
        &dir,
    ));

    wait_for_event(&dir.join("world.out"), "started", Duration::from_secs(60));
    // Into the second iteration (each agent evaluates its particle twice, 1 s each
    // and the recovery between, per iteration).
    std::thread::sleep(Duration::from_secs(4));
    net.set_right_link(false);
    let cut = Instant::now();
    let detected = wait_for_line(
        &dir.join("world.log"),
        "agent lost",
        Duration::from_secs(10),
    );
    for i in 4..8 {
        wait_for_line(
            &dir.join("coordinator.log"),
            &format!("agent {i} lost"),
            Duration::from_secs(10),
        );
    }
    let all_lost = cut.elapsed();
    // Longer than the lease (1 s) by far, then back.
    std::thread::sleep(Duration::from_secs(4).saturating_sub(cut.elapsed()));
    net.set_right_link(true);
    let back = Instant::now();
    eprintln!(
        "link cut: the world saw the first agent lost after {detected:?}, the coordinator all four after {all_lost:?}; restored after {:?}",
        cut.elapsed()
    );
    // The cut-off agents find the world back but declared dead: they leave.
    for i in 4..8 {
        let p = procs.get(&format!("agent-{i}"));
        p.expect = Expect::Anything;
        let status = p.wait(Duration::from_secs(60));
        let left = p
            .events()
            .into_iter()
            .find(|e| e["event"] == "left")
            .unwrap_or_else(|| panic!("agent {i} printed no `left` event ({status})"));
        assert_eq!(left["ok"], false, "{left}");
        assert!(
            left["reason"]
                .as_str()
                .unwrap()
                .contains("declared this agent dead"),
            "{left}"
        );
    }
    eprintln!(
        "the cut-off agents left {:?} after the link was back",
        back.elapsed()
    );
    procs.finish(Duration::from_secs(240));
    let z = summary(&out);
    // The four left agents hold every particle once; every evaluation counted.
    assert_eq!(
        z["holders"].as_object().unwrap().len(),
        4,
        "{}",
        z["holders"]
    );
    assert_eq!(
        held(&z),
        (0..population as u64).collect::<Vec<u64>>(),
        "{}",
        z["holders"]
    );
    assert_eq!(z["evaluations"], population * iterations * 2);
    assert_eq!(z["final_values"], 3 * 4);
    let faults = z["faults"].as_array().unwrap();
    let lost: Vec<&str> = faults.iter().map(|f| f["who"].as_str().unwrap()).collect();
    for i in 4..8 {
        assert!(lost.contains(&format!("agent/{i}").as_str()), "{faults:?}");
    }
    // Each came back once the link did, and was ignored.
    let log = std::fs::read_to_string(dir.join("coordinator.log")).unwrap();
    for i in 4..8 {
        assert!(
            log.contains(&format!("agent {i} reappeared after it was declared dead")),
            "{log}"
        );
    }
    let rows = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + iterations as usize, "{rows}");
    drop(net);
    let _ = std::fs::remove_dir_all(&dir);
}

//! Real bodies: `robot-agent --body khepera3|khepera4` processes learning over
//! zenoh with no `sim-world`, through the real Khepera drivers, the TCP I2C
//! relay, and fake robots at register level (`e2e::khepera`: the only mocks,
//! standing in for the robots' I2C buses; the Khepera IIIs' motion and IR
//! readings come from a `sim-world` World stepped on the wall clock).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::khepera::{Arena, Khepera4};
use e2e::{
    bin, free_port, held, membership, spawn, strings, summary, temp, wait, wait_for_event, Procs,
};

/// A worldless run: the coordinator listens, the agents connect to it.
fn config(dir: &Path, text: &str) -> String {
    let path = dir.join("run.toml");
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

fn coordinator(run: &str, config: &str, endpoint: &str, out: &Path, dir: &Path) -> e2e::Proc {
    spawn(
        "coordinator",
        "coordinator",
        &strings(&[
            "run",
            "-q",
            "--config",
            config,
            "--transport",
            "zenoh",
            "--run",
            run,
            "--listen",
            endpoint,
            "--patience",
            "60",
            "--out",
            &out.display().to_string(),
        ]),
        dir,
    )
}

fn agent(run: &str, id: usize, body: &str, i2c: &str, endpoint: &str, dir: &Path) -> e2e::Proc {
    let args = agent_args(run, id, body, i2c, endpoint);
    spawn("robot-agent", &format!("agent-{id}"), &args, dir)
}

/// The flags of robot `id`'s agent of `run` on `body` at `i2c`, meeting at
/// `endpoint`.
fn agent_args(run: &str, id: usize, body: &str, i2c: &str, endpoint: &str) -> Vec<String> {
    strings(&[
        "--run",
        run,
        "--id",
        &id.to_string(),
        "--body",
        body,
        "--i2c",
        i2c,
        "--connect",
        endpoint,
        "--patience",
        "60",
    ])
}

/// A worldless run `run` of the configuration `toml`: the coordinator listening
/// on a fresh port, and one `robot-agent --body BODY` per bus in `buses`
/// connecting to it. Returns the processes and the run's output folder.
fn worldless(run: &str, body: &str, toml: &str, buses: &[String], dir: &Path) -> (Procs, PathBuf) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = config(dir, toml);
    let out = dir.join("out");
    let mut procs = Procs(vec![coordinator(run, &cfg, &endpoint, &out, dir)]);
    for (r, bus) in buses.iter().enumerate() {
        procs.0.push(agent(run, r, body, bus, &endpoint, dir));
    }
    (procs, out)
}

#[test]
fn two_khepera3_agents_learn_together_over_zenoh_with_no_world_and_the_learned_controller_drives() {
    let dir = temp("k3-learn");
    let period = Duration::from_millis(16);
    // A small arena, so that an evaluation of 2 s meets walls and robots.
    let arena = Arena::new(2, 0.7, period, 7);
    let buses: Vec<String> = (0..2).map(|r| arena.i2c(r)).collect();
    let (mut procs, out) = worldless(
        "k3",
        "khepera3",
        "name = \"k3\"\nseed = 3\nrobots = 2\neval_span_s = 2.0\nfinal_evaluations = 2\n\
         final_span_s = 2.0\n[pso]\npopulation = 6\niterations = 5\nreevals = 0\n\
         [world]\ncontrol_period = 0.016\n[body]\nkind = \"khepera3\"\nrecovery_s = 0.5\n",
        &buses,
        &dir,
    );
    procs.finish(Duration::from_secs(180));
    let s = summary(&out);
    // Every evaluation went through the driver: 3 particles × 5 iterations per
    // agent, each of 125 ticks after 31 recovery ticks, and the final test.
    assert_eq!(s["evaluations"], 6 * 5);
    let weights = s["best_weights"].as_array().unwrap();
    assert_eq!(weights.len(), 24);
    for r in 0..2 {
        let t = &s["tick_timing"][r.to_string()];
        let ticks = t["ticks"].as_u64().unwrap();
        assert!(ticks >= 15 * (125 + 31) + 2 * (125 + 31), "{t}");
        // No tick was skipped silently: every tick the agent counted read the
        // ring once, and a missed deadline is counted as skipped.
        assert_eq!(arena.robot(r).ir_requests, ticks, "{t}");
        assert!(t["mean_late_s"].as_f64().unwrap() >= 0.0, "{t}");
        // The run is over: both wheels stopped.
        let k = arena.robot(r);
        assert_eq!((k.set_point(0), k.set_point(1)), (0, 0));
        // Start-up put both motors in normal mode, speed control, from I2C.
        for m in 0..2 {
            assert_eq!(
                (k.motors[m][0x28], k.motors[m][0x2C], k.motors[m][0x29]),
                (1, 3, 0)
            );
        }
    }
    // The fitness came from the encoders: a robot that stood still scores 0.
    assert!(
        s["best_fitness"].as_f64().unwrap() > 0.05,
        "{}",
        s["best_fitness"]
    );

    // The learned controller, replayed on robot 0, drives. As in the study's
    // final test, it is put down at random places (the world's own placement,
    // 4 of them, 2 s each), and the 1 s displacement is averaged over them: a
    // controller is judged on where robots start, not on one chosen spot.
    let mut moved = Vec::new();
    let mut line = serde_json::Value::Null;
    for k in 0..4 {
        arena.place_randomly(0, k);
        let from = arena.steps();
        let replay = Command::new(bin("robot-agent"))
            .args(strings(&[
                "replay",
                "--body",
                "khepera3",
                "--i2c",
                &arena.i2c(0),
                "--weights",
                &out.join("summary.json").display().to_string(),
                "--seconds",
                "2",
                "--period-ms",
                "16",
            ]))
            .stderr(Stdio::inherit())
            .output()
            .unwrap();
        assert!(replay.status.success());
        line =
            serde_json::from_slice(replay.stdout.split(|b| *b == b'\n').next().unwrap()).unwrap();
        assert_eq!(line["event"], "replayed");
        moved.push(arena.displacement_1s(0, from));
    }
    let moved = moved.iter().sum::<f64>() / moved.len() as f64;
    assert!(
        moved > 0.05,
        "mean displacement over 1 s {moved:.3} m: {line}"
    );
    eprintln!("replayed: mean displacement over 1 s {moved:.3} m; {line}");
    let k = arena.robot(0);
    assert_eq!((k.set_point(0), k.set_point(1)), (0, 0));

    // A controller learned on a Khepera III is refused by a Khepera IV, saying why.
    let refused = Command::new(bin("robot-agent"))
        .args(strings(&[
            "replay",
            "--body",
            "khepera4",
            "--i2c",
            "tcp:127.0.0.1:1",
            "--weights",
            &out.join("summary.json").display().to_string(),
        ]))
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("24 weights") && err.contains("Khepera III"),
        "{err}"
    );
}

#[test]
fn a_khepera4_agent_learns_at_an_8_ms_period_through_its_register_map_and_reports_its_lateness() {
    let dir = temp("k4-learn");
    let (k4, i2c, stop) = Khepera4::serve([120, 300, 900, 2500, 900, 300, 120, 60]);
    let (mut procs, out) = worldless(
        "k4",
        "khepera4",
        "name = \"k4\"\nseed = 5\nrobots = 1\neval_span_s = 0.4\nfinal_evaluations = 2\n\
         final_span_s = 0.4\n[pso]\npopulation = 3\niterations = 3\nreevals = 1\ndim = 22\n\
         [world]\ncontrol_period = 0.008\n[body]\nkind = \"khepera4\"\nrecovery_s = 0.08\n",
        std::slice::from_ref(&i2c),
        &dir,
    );
    procs.finish(Duration::from_secs(120));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let s = summary(&out);
    assert_eq!(s["evaluations"], 3 * 3 * 2);
    assert_eq!(s["best_weights"].as_array().unwrap().len(), 22);
    let t = &s["tick_timing"]["0"];
    let ticks = t["ticks"].as_u64().unwrap();
    // 18 evaluations and 2 final ones of 50 ticks, each after 10 recovery ticks.
    assert!(ticks > 20 * 60, "{t}");
    assert_eq!(t["recovery_ticks"], 20 * 10);
    assert_eq!(k4.ir_reads(), ticks, "every tick read the ring once: {t}");
    for key in [
        "mean_late_s",
        "max_late_s",
        "over_period",
        "skipped",
        "bus_errors",
    ] {
        assert!(t[key].is_number(), "{key} in {t}");
    }
    assert!((t["period_s"].as_f64().unwrap() - 0.008).abs() < 1e-12);
    eprintln!("8 ms period: {t}");
    // Speed control was set at start-up, and the wheels are stopped at the end.
    assert_eq!(k4.u8_at(0x17), 1);
    assert_eq!((k4.i16_at(0x18), k4.i16_at(0x1A)), (0, 0));
}

#[test]
fn sigterm_mid_evaluation_is_a_planned_leave_that_stops_both_wheels() {
    let dir = temp("k3-sigterm");
    let arena = Arena::new(1, 1.0, Duration::from_millis(32), 9);
    let (mut procs, _out) = worldless(
        "stop",
        "khepera3",
        "name = \"stop\"\nrobots = 1\neval_span_s = 5.0\n[pso]\npopulation = 2\niterations = 5\n\
         [body]\nkind = \"khepera3\"\nrecovery_s = 0.0\n",
        &[arena.i2c(0)],
        &dir,
    );
    wait_for_event(&dir.join("agent-0.out"), "ready", Duration::from_secs(60));
    // Wait until the wheels turn (the first evaluation is under way).
    let deadline = Instant::now() + Duration::from_secs(30);
    while arena.robot(0).set_point(0) == 0 && arena.robot(0).set_point(1) == 0 {
        assert!(Instant::now() < deadline, "the wheels never turned");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = procs.get("agent-0").pid();
    assert!(Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap()
        .success());
    let status = wait(&mut procs.get("agent-0").child, Duration::from_secs(10)).expect("it leaves");
    assert_eq!(
        status.code(),
        Some(3),
        "the status of a planned leave: {status}"
    );
    let k = arena.robot(0);
    assert_eq!((k.set_point(0), k.set_point(1)), (0, 0));
    let left = wait_for_event(&dir.join("agent-0.out"), "left", Duration::from_secs(1));
    assert_eq!(left["reason"], "planned-leave", "{left}");
    let log = std::fs::read_to_string(&procs.get("agent-0").log).unwrap();
    assert!(log.contains("SIGTERM: a planned leave"), "{log}");
    for p in &mut procs.0 {
        p.kill();
    }
}

/// The case the leave and rejoin exist for (SPEC §9.3): a Khepera III taken
/// out of a run for a battery swap and put back, with no world. Its agent is
/// SIGTERMed mid-run (a planned leave: the wheels stop, the others adopt its
/// particles), a new agent process on the same robot comes back with
/// `--rejoin` and is handed its particles again; meanwhile a fourth robot,
/// not in the run's start (`max_robots = 4`), joins it and takes its share.
/// Records count when they arrive, so the run is not reproducible, but its
/// invariants are: every particle held once at the end, each by its home,
/// and every evaluation counted once (plus one re-evaluation of each particle
/// taken back or taken on).
#[test]
fn a_khepera3_away_for_a_battery_swap_comes_back_with_its_particles_and_a_fourth_joins() {
    battery_swap("asynchronous");
}

#[test]
fn in_the_synchronous_schedule_a_khepera3_back_from_a_battery_swap_takes_its_particles_back_and_a_fourth_joins(
) {
    battery_swap("synchronous");
}

fn battery_swap(schedule: &str) {
    let run = format!("swap-{schedule}");
    let dir = temp(&format!("k3-{run}"));
    let arena = Arena::new(4, 1.0, Duration::from_millis(16), 5);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = config(
        &dir,
        &format!(
            "name = \"swap\"\nseed = 5\nrobots = 3\nmax_robots = 4\neval_span_s = 1.0\n\
             final_evaluations = 2\nfinal_span_s = 1.0\n[pso]\npopulation = 8\niterations = 6\n\
             reevals = 0\nschedule = \"{schedule}\"\n[world]\ncontrol_period = 0.016\n\
             [body]\nkind = \"khepera3\"\nrecovery_s = 0.25\n"
        ),
    );
    let out = dir.join("out");
    let mut procs = Procs(vec![coordinator(&run, &cfg, &endpoint, &out, &dir)]);
    for r in 0..3 {
        procs
            .0
            .push(agent(&run, r, "khepera3", &arena.i2c(r), &endpoint, &dir));
    }
    wait_for_event(&dir.join("agent-1.out"), "ready", Duration::from_secs(60));
    // A few evaluations in, robot 1 is taken out: its wheels stop.
    let deadline = Instant::now() + Duration::from_secs(30);
    while arena.robot(1).set_point(0) == 0 && arena.robot(1).set_point(1) == 0 {
        assert!(Instant::now() < deadline, "robot 1's wheels never turned");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_secs(3));
    signal("-TERM", procs.get("agent-1").pid());
    let status = procs.get("agent-1").wait(Duration::from_secs(10));
    assert_eq!(status.code(), Some(3), "a planned leave: {status}");
    procs.get("agent-1").expect = e2e::Expect::Anything;
    let k = arena.robot(1);
    assert_eq!((k.set_point(0), k.set_point(1)), (0, 0), "robot 1 left");
    // The swap, then the same robot back with a new process; and robot 3
    // joins.
    std::thread::sleep(Duration::from_secs(1));
    let mut back = agent_args(&run, 1, "khepera3", &arena.i2c(1), &endpoint);
    back.push("--rejoin".into());
    procs
        .0
        .push(spawn("robot-agent", "agent-1-back", &back, &dir));
    procs
        .0
        .push(agent(&run, 3, "khepera3", &arena.i2c(3), &endpoint, &dir));
    procs.finish(Duration::from_secs(240));
    let s = summary(&out);
    assert_eq!(held(&s), (0..8).collect::<Vec<u64>>(), "{}", s["holders"]);
    // Blocks [0, 1, 2], [3, 4, 5], [6, 7]; the joiner takes ⌊8 / 4⌋ = 2, the
    // last of blocks 0 and 1.
    for (r, home) in [
        ("0", vec![0, 1]),
        ("1", vec![3, 4]),
        ("2", vec![6, 7]),
        ("3", vec![2, 5]),
    ] {
        assert_eq!(s["holders"][r], serde_json::json!(home), "{}", s["holders"]);
    }
    assert_eq!(s["evaluations"], 8 * 6 + 2 + 2);
    let events: Vec<(String, u64)> = membership(&s)
        .into_iter()
        .map(|(event, robot, _, _)| (event, robot))
        .collect();
    for e in [("leave", 1), ("rejoin", 1), ("join", 3)] {
        assert!(
            events.contains(&(e.0.to_string(), e.1)),
            "{e:?} in {events:?}"
        );
    }
    assert_eq!(events.len(), 3, "{events:?}");
    assert_eq!(s["faults"].as_array().unwrap().len(), 0, "{}", s["faults"]);
    // Every robot's wheels stopped at the end.
    for r in 0..4 {
        let k = arena.robot(r);
        assert_eq!((k.set_point(0), k.set_point(1)), (0, 0), "robot {r}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Sends `signal` to `pid`.
fn signal(signal: &str, pid: u32) {
    assert!(Command::new("kill")
        .args([signal, &pid.to_string()])
        .status()
        .unwrap()
        .success());
}

/// How long until both of the Khepera IV's set points read 0 (at most 5 s).
fn until_stopped(k4: &Khepera4) -> Duration {
    let t0 = Instant::now();
    while (k4.i16_at(0x18), k4.i16_at(0x1A)) != (0, 0) {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the wheels never stopped"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    t0.elapsed()
}

/// Waits until a wheel of the Khepera IV turns.
fn until_driving(k4: &Khepera4) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while (k4.i16_at(0x18), k4.i16_at(0x1A)) == (0, 0) {
        assert!(Instant::now() < deadline, "the wheels never turned");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The processes whose command line holds `needle`.
fn processes_with(needle: &str) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| {
                    String::from_utf8_lossy(&c)
                        .replace('\0', " ")
                        .contains(needle)
                })
                .unwrap_or(false)
        })
        .collect()
}

/// Nothing on a Khepera IV stops its wheels when the program driving them
/// dies: the agent drives its bus through its own watchdog child (`--watchdog`,
/// on by default for a local bus), which stops them when the agent hangs
/// (SIGSTOP) and when it is SIGKILLed, within half a second, and then exits.
#[test]
fn a_hung_or_sigkilled_khepera4_agent_has_its_wheels_stopped_by_its_watchdog() {
    let dir = temp("k4-watchdog");
    let (k4, i2c, stop) = Khepera4::serve([120, 300, 900, 2500, 900, 300, 120, 60]);
    let cfg = config(
        &dir,
        "name = \"dog\"\nrobots = 1\neval_span_s = 5.0\n[pso]\npopulation = 2\niterations = 20\ndim = 22\n\
         [world]\ncontrol_period = 0.008\n[body]\nkind = \"khepera4\"\nrecovery_s = 0.0\n",
    );
    // One learning run of the robot, its agent started with `--watchdog WHEN`.
    let learn = |when: &str| {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let out = dir.join(format!("out-{when}"));
        let mut procs = Procs(vec![coordinator("dog", &cfg, &endpoint, &out, &dir)]);
        let mut args = agent_args("dog", 0, "khepera4", &i2c, &endpoint);
        args.extend(strings(&["--watchdog", when]));
        procs
            .0
            .push(spawn("robot-agent", &format!("agent-{when}"), &args, &dir));
        wait_for_event(
            &dir.join(format!("agent-{when}.out")),
            "ready",
            Duration::from_secs(60),
        );
        until_driving(&k4);
        procs
    };
    let watchdog = format!("relay --once --body khepera4 --i2c {i2c}");
    let mut procs = learn("on");
    assert_eq!(processes_with(&watchdog).len(), 1, "one watchdog child");
    let agent = procs.0.last_mut().unwrap();
    // Hung: the wheels stop; woken, it drives again.
    signal("-STOP", agent.pid());
    let hung = until_stopped(&k4);
    std::thread::sleep(Duration::from_millis(300));
    signal("-CONT", agent.pid());
    until_driving(&k4);
    // SIGKILLed: the wheels stop, and the watchdog ends.
    let t0 = Instant::now();
    agent.kill();
    until_stopped(&k4);
    let killed = t0.elapsed();
    eprintln!("wheels stopped {hung:?} after SIGSTOP, {killed:?} after SIGKILL");
    assert!(hung < Duration::from_millis(500), "{hung:?} after SIGSTOP");
    assert!(
        killed < Duration::from_millis(500),
        "{killed:?} after SIGKILL"
    );
    let deadline = Instant::now() + Duration::from_secs(5);
    while !processes_with(&watchdog).is_empty() {
        assert!(Instant::now() < deadline, "the watchdog outlived its agent");
        std::thread::sleep(Duration::from_millis(20));
    }
    for p in &mut procs.0 {
        p.kill();
    }
    // The control: with no watchdog, a SIGKILLed agent leaves the wheels turning.
    let mut procs = learn("off");
    assert!(processes_with(&watchdog).is_empty(), "no watchdog child");
    procs.0.last_mut().unwrap().kill();
    std::thread::sleep(Duration::from_millis(500));
    assert_ne!(
        (k4.i16_at(0x18), k4.i16_at(0x1A)),
        (0, 0),
        "the control: nothing else stops the wheels"
    );
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for p in &mut procs.0 {
        p.kill();
    }
}

/// A measurement, not a check: the tick timing of a Khepera IV agent at its
/// 8 ms period without and with the wheels' watchdog between it and the bus
/// (`cargo test -p e2e --test bodies measure_the_watchdog -- --ignored
/// --nocapture`).
#[test]
#[ignore]
fn measure_the_watchdog_at_8_ms() {
    let dir = temp("k4-measure");
    let cfg = config(
        &dir,
        "name = \"m\"\nseed = 5\nrobots = 1\neval_span_s = 1.0\nfinal_evaluations = 2\n\
         final_span_s = 1.0\n[pso]\npopulation = 3\niterations = 3\nreevals = 1\ndim = 22\n\
         [world]\ncontrol_period = 0.008\n[body]\nkind = \"khepera4\"\nrecovery_s = 0.08\n",
    );
    for when in ["off", "on", "off", "on"] {
        let (_k4, i2c, stop) = Khepera4::serve([120, 300, 900, 2500, 900, 300, 120, 60]);
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let out = dir.join(format!("out-{when}"));
        let mut procs = Procs(vec![coordinator("m", &cfg, &endpoint, &out, &dir)]);
        let mut args = agent_args("m", 0, "khepera4", &i2c, &endpoint);
        args.extend(strings(&["--watchdog", when]));
        procs
            .0
            .push(spawn("robot-agent", &format!("agent-{when}"), &args, &dir));
        procs.finish(Duration::from_secs(120));
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        eprintln!("watchdog {when}: {}", summary(&out)["tick_timing"]["0"]);
    }
}

/// A measurement, not a check (run it by hand, with release binaries):
/// `cargo build --release --workspace && E2E_BIN_DIR=target/release cargo test
/// --release -p e2e --test bodies -- --ignored --nocapture`. Four Khepera III
/// agents at the real 32 ms period; prints each one's tick timing and peak
/// resident memory.
#[test]
#[ignore]
fn measure_four_khepera3_agents_at_32_ms() {
    let dir = temp("k3-measure");
    let arena = Arena::new(4, 1.0, Duration::from_millis(32), 3);
    let buses: Vec<String> = (0..4).map(|r| arena.i2c(r)).collect();
    let (mut procs, out) = worldless(
        "measure",
        "khepera3",
        "name = \"measure\"\nseed = 1\nrobots = 4\neval_span_s = 3.0\nfinal_evaluations = 2\n\
         final_span_s = 3.0\n[pso]\npopulation = 8\niterations = 4\nreevals = 0\n\
         [body]\nkind = \"khepera3\"\nrecovery_s = 1.0\n",
        &buses,
        &dir,
    );
    let pids: Vec<u32> = procs.0[1..].iter().map(|p| p.pid()).collect();
    let mut peak = [0u64; 4];
    let deadline = Instant::now() + Duration::from_secs(300);
    while !std::fs::exists(out.join("summary.json")).unwrap() && Instant::now() < deadline {
        for (k, pid) in pids.iter().enumerate() {
            let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
            if let Some(kb) = status
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse::<u64>().ok())
            {
                peak[k] = peak[k].max(kb);
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    procs.finish(Duration::from_secs(60));
    let s = summary(&out);
    for r in 0..4 {
        println!(
            "robot {r}: peak RSS {} kB, timing {}",
            peak[r],
            s["tick_timing"][r.to_string()]
        );
    }
}

#[test]
fn a_realtime_world_runs_the_distributed_swarm_at_robot_pace() {
    let dir = temp("realtime-world");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut procs = Procs(vec![spawn(
        "sim-world",
        "world",
        &strings(&[
            "--run",
            "paced",
            "--listen",
            &endpoint,
            "--patience",
            "60",
            "--realtime",
        ]),
        &dir,
    )]);
    procs.0.push(spawn(
        "robot-agent",
        "agent-0",
        &strings(&[
            "--run",
            "paced",
            "--id",
            "0",
            "--connect",
            &endpoint,
            "--patience",
            "60",
        ]),
        &dir,
    ));
    let out = dir.join("out");
    let mut args = e2e::run_args(1, 2, 1, 1.0, &out);
    args.extend(e2e::zenoh_args("paced", &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    procs.finish(Duration::from_secs(120));
    let f = wait_for_event(&dir.join("world.out"), "finished", Duration::from_secs(1));
    let (ticks, seconds) = (f["ticks"].as_f64().unwrap(), f["seconds"].as_f64().unwrap());
    // 4 evaluations of 1 s and 3 final ones of 2 s: about 310 ticks, none
    // faster than the 32 ms period (an unpaced world runs them in a fraction of
    // a second).
    assert!(ticks > 300.0, "{f}");
    assert!(
        seconds >= (ticks - 2.0) * 0.032,
        "{ticks} ticks in {seconds} s: {f}"
    );
}

#[test]
fn a_killed_real_body_agent_has_its_particles_adopted_by_the_survivors() {
    let dir = temp("k3-kill");
    let arena = Arena::new(3, 1.0, Duration::from_millis(16), 4);
    let buses: Vec<String> = (0..3).map(|r| arena.i2c(r)).collect();
    let (mut procs, out) = worldless(
        "kill",
        "khepera3",
        "name = \"kill\"\nseed = 2\nrobots = 3\neval_span_s = 0.5\nfinal_evaluations = 1\n\
         final_span_s = 0.5\n[pso]\npopulation = 6\niterations = 6\nreevals = 0\n\
         [world]\ncontrol_period = 0.016\n[body]\nkind = \"khepera3\"\nrecovery_s = 0.1\n",
        &buses,
        &dir,
    );
    for r in 0..3 {
        wait_for_event(
            &dir.join(format!("agent-{r}.out")),
            "ready",
            Duration::from_secs(60),
        );
    }
    // SIGKILL agent 1 mid-run (its `tcp:` bus has no watchdog here, so nothing
    // stops its wheels; on a robot the relay's or the agent's own would).
    std::thread::sleep(Duration::from_secs(3));
    procs.get("agent-1").kill();
    procs.finish(Duration::from_secs(120));
    let s = summary(&out);
    let faults = s["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0]["who"], "agent/1");
    assert_eq!(faults[0]["kind"], "agent_lost", "{faults:?}");
    assert!(
        faults[0]["what"]
            .as_str()
            .unwrap()
            .contains("adopted by agent"),
        "{faults:?}"
    );
    // The survivors hold the whole population and finished the run.
    assert_eq!(
        e2e::held(&s),
        (0..6).collect::<Vec<u64>>(),
        "{}",
        s["holders"]
    );
    assert_eq!(s["evaluations"], 6 * 6);
    for r in [0, 2] {
        let k = arena.robot(r);
        assert_eq!((k.set_point(0), k.set_point(1)), (0, 0));
        assert!(s["tick_timing"][r.to_string()]["ticks"].as_u64().unwrap() > 0);
    }
}

//! Robots that leave and come back (SPEC §9.3) with real processes over zenoh:
//! a scripted leave carried out for real (the agent process exits with the
//! status of a planned leave, a new one started with `--rejoin` brings the
//! robot back) gives the local driver's run bit for bit; a SIGKILL and a
//! restart with the same id keeps every invariant, and so does a planned leave
//! asked over the bus (`coordinator leave`) and its rejoin.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use e2e::*;
use serde_json::Value;

fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn rejoiner(run: &str, robot: usize, endpoint: &str, dir: &Path, extra: &[&str]) -> Proc {
    let mut args = strings(&[
        "--run",
        run,
        "--id",
        &robot.to_string(),
        "--connect",
        endpoint,
        "--patience",
        "60",
        "--rejoin",
    ]);
    args.extend(strings(extra));
    spawn("robot-agent", &format!("agent-{robot}-again"), &args, dir)
}

/// `coordinator leave` for `robot` of `run`, run to its end.
fn ask_to_leave(run: &str, robot: &str, endpoint: &str, patience: &str) -> std::process::Output {
    Command::new(bin("coordinator"))
        .args(strings(&[
            "leave",
            "--run",
            run,
            "--robot",
            robot,
            "--connect",
            endpoint,
            "--patience",
            patience,
        ]))
        .output()
        .unwrap()
}

/// The leaving notice `coordinator leave --robot 1` printed, checked: robot 1
/// left with its block [2, 3], and the command said how to bring it back.
fn robot_1_left(asked: &std::process::Output) -> Value {
    let said = String::from_utf8_lossy(&asked.stderr);
    assert!(asked.status.success(), "{said}");
    let notice: Value = serde_json::from_slice(&asked.stdout).unwrap();
    assert_eq!(
        (notice["event"].as_str(), notice["robot"].as_u64()),
        (Some("left"), Some(1))
    );
    assert_eq!(notice["particles"], serde_json::json!([2, 3]));
    assert!(said.contains("--rejoin"), "{said}");
    notice
}

#[test]
fn a_scripted_leave_carried_out_by_real_processes_is_the_local_drivers_run_bit_for_bit() {
    // The bus loses one of robot 2's records on its way to the rejoiner (the
    // hidden fault injection `--lose-record`): it asks robot 2 for it again,
    // and the run is still the local driver's.
    scripted_leave("asynchronous", &["--lose-record", "2:3"]);
}

#[test]
fn a_scripted_leave_in_the_synchronous_schedule_by_real_processes_keeps_the_invariants() {
    scripted_leave("synchronous", &[]);
}

/// Robot 1 of 4 leaves at 10 simulated seconds and is back 8 s later, over
/// zenoh in `schedule`, its new process started with `rejoiner_args`.
fn scripted_leave(schedule: &str, rejoiner_args: &[&str]) {
    let run = format!("leave-{schedule}");
    let dir = temp(&run);
    let extra = strings(&["--schedule", schedule, "--leave", "1,10,8"]);
    let (mut procs, endpoint) = swarm(&run, 4, &dir);
    let mut args = run_args(4, 8, 5, 2.0, &dir.join("out"));
    args.extend(extra.iter().cloned());
    args.extend(zenoh_args(&run, &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    // Agent 1 leaves at 10 simulated seconds: its process ends with the status
    // of a planned leave, and a new one brings the robot back, as spawn.sh does.
    let status = procs.get("agent-1").wait(Duration::from_secs(120));
    assert_eq!(status.code(), Some(3), "{status}");
    let left = procs.get("agent-1").events();
    assert_eq!(left.last().unwrap()["reason"], "planned-leave", "{left:?}");
    procs.get("agent-1").expect = Expect::Anything;
    procs
        .0
        .push(rejoiner(&run, 1, &endpoint, &dir, rejoiner_args));
    procs.finish(Duration::from_secs(240));
    if rejoiner_args.contains(&"--lose-record") {
        let log = std::fs::read_to_string(dir.join("agent-1-again.log")).unwrap();
        assert!(log.contains("--lose-record: dropped"), "{log}");
        assert!(log.contains("asking their publishers again"), "{log}");
    }
    let z = summary(&dir.join("out"));
    let l = local_with(4, 8, 5, 2.0, &dir.join("local"), &extra);
    if schedule == "asynchronous" {
        assert_same_learning(&z, &l);
        assert_eq!(membership(&z), membership(&l));
        let zi = std::fs::read_to_string(dir.join("out/iterations.csv")).unwrap();
        let li = std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap();
        assert_eq!(zi, li);
    }
    // (The synchronous schedule takes records as they arrive: only the
    // asynchronous one has the world count them, so over a real bus the tick
    // a robot takes its particles back at can differ from the local
    // driver's, and with it the arena its evaluations share. Its invariants
    // hold all the same.)
    // The invariants: the whole population held once, robot 1 holding its own
    // block again, each evaluation counted once plus its 2 re-evaluations.
    assert_eq!(held(&z), (0..8).collect::<Vec<u64>>(), "{}", z["holders"]);
    assert_eq!(z["holders"]["1"], serde_json::json!([2, 3]));
    assert_eq!(z["evaluations"], 8 * 5 * 2 + 2);
    let m = membership(&z);
    assert_eq!(m.len(), 2, "{m:?}");
    assert_eq!((m[0].0.as_str(), m[0].1, m[0].2), ("leave", 1, 313));
    assert_eq!((m[1].0.as_str(), m[1].1), ("rejoin", 1));
    assert_eq!(m[1].3, serde_json::json!([2, 3]));
    assert!(
        z["faults"].as_array().unwrap().is_empty(),
        "{}",
        z["faults"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Robot 1 asked over the bus (`coordinator leave`): the command returns its
/// leaving notice, the agent ends with the status of a planned leave, the
/// others adopt its particles and the run ends with every evaluation counted
/// once and nothing lost.
#[test]
fn coordinator_leave_asks_a_robot_to_leave_and_the_others_adopt_its_particles() {
    let dir = temp("asked");
    let (mut procs, endpoint) = swarm("asked", 4, &dir);
    let mut args = run_args(4, 8, 20, 4.0, &dir.join("out"));
    args.extend(strings(&["--schedule", "asynchronous"]));
    args.extend(zenoh_args("asked", &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    wait_for_event(&procs.get("world").out, "started", Duration::from_secs(60));
    // A robot the run does not have: refused by name.
    let wrong = ask_to_leave("asked", "9", &endpoint, "20");
    let said = String::from_utf8_lossy(&wrong.stderr);
    assert!(!wrong.status.success());
    assert!(
        said.contains("has 4 robots") && said.contains("no robot 9"),
        "{said}"
    );
    let notice = robot_1_left(&ask_to_leave("asked", "1", &endpoint, "30"));
    let status = procs.get("agent-1").wait(Duration::from_secs(60));
    assert_eq!(status.code(), Some(3), "{status}");
    let left = procs.get("agent-1").events();
    assert_eq!(left.last().unwrap()["reason"], "planned-leave", "{left:?}");
    procs.get("agent-1").expect = Expect::Anything;
    procs.finish(Duration::from_secs(300));
    let z = summary(&dir.join("out"));
    assert_eq!(held(&z), (0..8).collect::<Vec<u64>>(), "{}", z["holders"]);
    let ones = &z["holders"]["1"];
    assert!(
        ones.is_null() || ones == &serde_json::json!([]),
        "{}",
        z["holders"]
    );
    assert_eq!(z["evaluations"], 8 * 20 * 2);
    let m = membership(&z);
    assert_eq!(m.len(), 1, "{m:?}");
    assert_eq!((m[0].0.as_str(), m[0].1), ("leave", 1));
    assert_eq!(m[0].2, notice["tick"].as_u64().unwrap());
    assert!(
        z["faults"].as_array().unwrap().is_empty(),
        "{}",
        z["faults"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A kill and a restart with the same id, and a planned leave asked over the
/// bus and a rejoin, in one run of real processes. A record the bus loses on
/// its way to a rejoiner (one in about 25 runs here before records were asked
/// for again) is fetched from its publisher: no stall, no agent declared dead
/// but the killed one.
#[test]
fn a_sigkilled_agent_restarted_and_one_asked_to_leave_take_their_particles_back() {
    kill_and_leave("asynchronous");
}

#[test]
fn in_the_synchronous_schedule_a_sigkilled_agent_restarted_and_one_that_left_take_theirs_back() {
    kill_and_leave("synchronous");
}

fn kill_and_leave(schedule: &str) {
    let run = format!("rejoin-{schedule}");
    let dir = temp(&run);
    let (mut procs, endpoint) = swarm(&run, 4, &dir);
    let mut args = run_args(4, 8, 30, 4.0, &dir.join("out"));
    args.extend(strings(&["--schedule", schedule]));
    args.extend(zenoh_args(&run, &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    let world = procs.get("world").out.clone();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while !events(&world).iter().any(|e| e["event"] == "started") {
        assert!(
            std::time::Instant::now() < deadline,
            "the world never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    // Robot 1 asked over the bus: the command returns its leaving notice, the
    // agent ends with the status of a planned leave, a new one comes back.
    let notice = robot_1_left(&ask_to_leave(&run, "1", &endpoint, "30"));
    let status = procs.get("agent-1").wait(Duration::from_secs(60));
    assert_eq!(status.code(), Some(3), "{status}");
    procs.get("agent-1").expect = Expect::Anything;
    procs.0.push(rejoiner(&run, 1, &endpoint, &dir, &[]));
    // Robot 2 killed and restarted with the same id.
    procs.get("agent-2").kill();
    std::thread::sleep(Duration::from_millis(500));
    procs.0.push(rejoiner(&run, 2, &endpoint, &dir, &[]));
    procs.finish(Duration::from_secs(300));
    let z = summary(&dir.join("out"));
    assert_eq!(held(&z), (0..8).collect::<Vec<u64>>(), "{}", z["holders"]);
    assert_eq!(
        z["holders"]["1"],
        serde_json::json!([2, 3]),
        "{}",
        z["holders"]
    );
    assert_eq!(
        z["holders"]["2"],
        serde_json::json!([4, 5]),
        "{}",
        z["holders"]
    );
    // Each rejoin re-evaluates the personal bests it takes back once.
    assert_eq!(z["evaluations"], 8 * 30 * 2 + 2 + 2);
    let faults = z["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0]["who"], "agent/2");
    let mut m = membership(&z);
    m.sort_by_key(|e| (e.1, e.2));
    let what: Vec<(&str, u64)> = m.iter().map(|e| (e.0.as_str(), e.1)).collect();
    assert_eq!(what, [("leave", 1), ("rejoin", 1), ("rejoin", 2)], "{m:?}");
    assert_eq!(m[0].2, notice["tick"].as_u64().unwrap());
    // Handed back by whichever agents held them, in the order they did.
    let sorted = |v: &Value| {
        let mut p: Vec<u64> = v
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_u64)
            .collect();
        p.sort_unstable();
        p
    };
    assert_eq!(sorted(&m[1].3), [2, 3]);
    assert_eq!(sorted(&m[2].3), [4, 5]);
    assert!(m[2].2 > 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A robot that was not in the run's start joins it (SPEC §9.3,
/// `--max-robots`): a fifth agent process, started with a new id while four
/// learn, comes in without `--rejoin`, is handed its share of the particles
/// (⌊12 / 5⌋ = 2, the last of blocks 0 and 1), re-evaluates their personal
/// bests once, and holds them at the end; nobody is declared dead.
#[test]
fn a_fifth_agent_joins_a_four_robot_run_and_ends_up_holding_particles() {
    let dir = temp("join");
    let (mut procs, endpoint) = swarm("join", 4, &dir);
    let mut args = run_args(4, 12, 30, 4.0, &dir.join("out"));
    args.extend(strings(&[
        "--schedule",
        "asynchronous",
        "--max-robots",
        "5",
    ]));
    args.extend(zenoh_args("join", &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    let world = procs.get("world").out.clone();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while !events(&world).iter().any(|e| e["event"] == "started") {
        assert!(
            std::time::Instant::now() < deadline,
            "the world never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let joiner = strings(&[
        "--run",
        "join",
        "--id",
        "4",
        "--connect",
        &endpoint,
        "--patience",
        "60",
    ]);
    procs.0.push(spawn("robot-agent", "agent-4", &joiner, &dir));
    procs.finish(Duration::from_secs(300));
    let z = summary(&dir.join("out"));
    assert_eq!(held(&z), (0..12).collect::<Vec<u64>>(), "{}", z["holders"]);
    assert_eq!(
        z["holders"]["4"],
        serde_json::json!([2, 5]),
        "{}",
        z["holders"]
    );
    assert_eq!(
        z["holders"]["0"],
        serde_json::json!([0, 1]),
        "{}",
        z["holders"]
    );
    assert_eq!(
        z["holders"]["1"],
        serde_json::json!([3, 4]),
        "{}",
        z["holders"]
    );
    assert_eq!(z["evaluations"], 12 * 30 * 2 + 2);
    let faults = z["faults"].as_array().unwrap();
    assert!(faults.is_empty(), "{faults:?}");
    let m = membership(&z);
    assert_eq!(m.len(), 1, "{m:?}");
    assert_eq!((m[0].0.as_str(), m[0].1), ("join", 4), "{m:?}");
    assert!(m[0].2 > 0, "it came in during the run: {m:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scripted join (`--join 4,10`) carried out by real processes: the fifth
/// agent starts with the others (as `launch/spawn.sh --join 0` does), the world
/// takes its robot in at 10 simulated seconds, and the run is the local
/// driver's bit for bit.
#[test]
fn a_scripted_join_carried_out_by_real_processes_is_the_local_drivers_run_bit_for_bit() {
    let dir = temp("sjoin");
    let extra = strings(&[
        "--schedule",
        "asynchronous",
        "--max-robots",
        "5",
        "--join",
        "4,10",
    ]);
    let (mut procs, endpoint) = swarm("sjoin", 4, &dir);
    let mut args = run_args(4, 12, 5, 2.0, &dir.join("out"));
    args.extend(extra.iter().cloned());
    args.extend(zenoh_args("sjoin", &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    let joiner = strings(&[
        "--run",
        "sjoin",
        "--id",
        "4",
        "--connect",
        &endpoint,
        "--patience",
        "60",
    ]);
    procs.0.push(spawn("robot-agent", "agent-4", &joiner, &dir));
    procs.finish(Duration::from_secs(240));
    let z = summary(&dir.join("out"));
    let l = local_with(4, 12, 5, 2.0, &dir.join("local"), &extra);
    assert_same_learning(&z, &l);
    assert_eq!(membership(&z), membership(&l));
    let zi = std::fs::read_to_string(dir.join("out/iterations.csv")).unwrap();
    let li = std::fs::read_to_string(dir.join("local/iterations.csv")).unwrap();
    assert_eq!(zi, li);
    let m = membership(&z);
    assert_eq!(m.len(), 1, "{m:?}");
    // In at the end of tick round(10 / 0.032) = 313, seen from the next.
    assert_eq!((m[0].0.as_str(), m[0].1, m[0].2), ("join", 4, 314));
    assert_eq!(m[0].3, serde_json::json!([2, 5]));
    assert_eq!(z["holders"]["4"], serde_json::json!([2, 5]));
    assert_eq!(z["evaluations"], 12 * 5 * 2 + 2);
    assert!(
        z["faults"].as_array().unwrap().is_empty(),
        "{}",
        z["faults"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

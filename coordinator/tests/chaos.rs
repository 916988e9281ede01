//! The soak's chaos in the in-process mesh of the real nodes, under the
//! virtual clock: one run of 8 robots takes about twenty kills, restarts with
//! `--rejoin`, planned leaves, stopped processes and world restarts one after
//! the other, drawn at random from a seed, and must keep the invariants of
//! SPEC §9.3: every particle held once at the end, every iteration done, no
//! adoption refused, and each evaluation counted once: Np · Ni · (Nre + 1) plus
//! one re-evaluation per particle handed back at a rejoin.

use std::time::Duration;

use coordinator::run::lockstep::{run_mesh, Scripted};
use coordinator::RunConfig;
use robot_agent::Schedule;

fn config(seed: u64) -> RunConfig {
    config_of(seed, Schedule::Asynchronous)
}

/// The schedule of the sweeps ([`many_seeds`], [`minimize`]): `SYNC=1` for the
/// synchronous one.
fn swept() -> Schedule {
    if std::env::var("SYNC").is_ok() {
        Schedule::Synchronous
    } else {
        Schedule::Asynchronous
    }
}

fn config_of(seed: u64, schedule: Schedule) -> RunConfig {
    let mut c = RunConfig {
        seed,
        robots: 8,
        eval_span_s: 2.0,
        final_evaluations: 2,
        final_span_s: 2.0,
        ..RunConfig::default()
    };
    c.pso.population = 24;
    c.pso.iterations = 8;
    c.pso.schedule = schedule;
    c.validate().unwrap();
    c
}

/// A small generator for the scripts (splitmix64).
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// Faults every `gap` ticks on average up to tick `until`, one robot at a
/// time: a killed robot is brought back before another fault.
fn chaos(seed: u64, robots: u16, gap: u64, until: u64) -> Vec<Scripted> {
    let mut d = Draw(seed);
    let mut script = Vec::new();
    let mut tick = 20;
    while tick < until {
        let robot = d.below(robots as u64) as u16;
        match d.below(5) {
            0 | 1 => {
                script.push(Scripted::Kill { robot, tick });
                tick += 1 + d.below(gap);
                script.push(Scripted::Rejoin { robot, tick });
            }
            2 => script.push(Scripted::Leave { robot, tick }),
            3 => script.push(Scripted::Hang {
                robot,
                tick,
                duration: Duration::from_millis(500 + 500 * d.below(6)),
            }),
            _ => script.push(Scripted::WorldRestart {
                tick,
                down: Duration::from_millis(100 + 100 * d.below(5)),
            }),
        }
        tick += 1 + d.below(2 * gap);
    }
    script
}

/// Runs the chaos of seeds 0..20 and prints what each run kept (`cargo
/// nextest run -p coordinator --test chaos --run-ignored only explore
/// --no-capture`): the counts, each particle's evaluations beyond Np · Ni ·
/// (Nre + 1) / Np, and the rejoins with the particles they took back.
#[test]
#[ignore]
fn explore() {
    for seed in 0..20u64 {
        let c = config(seed);
        let script = chaos(seed, 8, 150, 2500);
        let mesh = match run_mesh(&c, &script) {
            Ok(mesh) => mesh,
            Err(e) => {
                println!("seed {seed}: faults {} ERROR {e:#}", script.len());
                continue;
            }
        };
        let r = &mesh.outcome.result;
        let back = handed_back(&mesh);
        println!(
            "seed {seed}: faults {} held {:?} iters {} evals {} expected {} + {back} alarms {:?} left {:?}",
            script.len(),
            mesh.held().len(),
            r.iterations.len(),
            r.evaluations,
            c.pso.evaluations(),
            mesh.alarms,
            mesh.left.iter().filter(|(_, l)| l.is_err()).collect::<Vec<_>>()
        );
        let per = (c.pso.iterations * (c.pso.reevals + 1)) as i64;
        let mut counts = std::collections::BTreeMap::new();
        for r in &mesh.reports {
            for p in &r.particles {
                let e = counts.entry(p.particle).or_insert((0, 0));
                *e = (*e).max((r.iteration, p.evaluations));
            }
        }
        let extra: Vec<_> = counts
            .iter()
            .filter(|(_, (_, n))| *n as i64 != per)
            .map(|(p, (k, n))| (*p, *k, *n as i64 - per))
            .collect();
        println!("   per particle (id, last step, extra): {extra:?}");
        for m in r.membership.iter().filter(|m| m.event == "rejoin") {
            println!(
                "   rejoin {} at {} {:?} from {}",
                m.robot, m.tick, m.particles, m.particles_from
            );
        }
    }
}

/// Every seed of `SEEDS` (`a..b`, default `0..100`) through [`broken`], in the
/// chaos above or, with `JOIN=1`, in that of a run robots join; prints each
/// seed that breaks an invariant and a tally, and fails if any did (`SEEDS=0..500
/// JOIN=1 cargo nextest run -p coordinator --test chaos --run-ignored only
/// many_seeds --no-capture`). A seed it names is minimised with `minimize`.
#[test]
#[ignore]
fn many_seeds() {
    let range = std::env::var("SEEDS").unwrap_or_else(|_| "0..100".into());
    let (a, b) = range
        .split_once("..")
        .and_then(|(a, b)| Some((a.parse::<u64>().ok()?, b.parse::<u64>().ok()?)))
        .expect("SEEDS is a range a..b");
    let join = std::env::var("JOIN").is_ok();
    let mut bad = Vec::new();
    for seed in a..b {
        let (c, script) = run_of(seed, join);
        if let Some(why) = broken(&c, &script) {
            println!("seed {seed}: {why}");
            bad.push(seed);
        }
    }
    println!(
        "{} of {} seeds broke an invariant{}: {bad:?}",
        bad.len(),
        b.saturating_sub(a),
        if join { " (with joins)" } else { "" }
    );
    assert!(bad.is_empty());
}

/// The run and the script of `seed`: the chaos above, or with `join` that of
/// a run robots join.
fn run_of(seed: u64, join: bool) -> (RunConfig, Vec<Scripted>) {
    if join {
        joining_chaos(seed, swept())
    } else {
        (config_of(seed, swept()), chaos(seed, 8, 150, 2500))
    }
}

/// The particles handed back at the rejoins the summary lists.
fn handed_back(mesh: &coordinator::run::lockstep::MeshResult) -> usize {
    mesh.outcome
        .result
        .membership
        .iter()
        .filter(|m| m.event == "rejoin" || m.event == "join")
        .map(|m| m.particles.len())
        .sum()
}

/// Whether `alarm` says a particle adopted two iterations behind catches up
/// (the synchronous schedule, after deaths one after the other): the run
/// differs from an undisturbed one, but no invariant breaks.
fn catches_up(alarm: &str) -> bool {
    alarm.contains("it catches up here")
}

/// What breaks an invariant in this run, if anything.
fn broken(c: &RunConfig, script: &[Scripted]) -> Option<String> {
    match run_mesh(c, script) {
        Ok(mesh) => {
            let r = &mesh.outcome.result;
            let expected = c.pso.evaluations() + handed_back(&mesh) as u64;
            if mesh.held().len() != c.pso.population as usize {
                Some(format!("held {:?}", mesh.held()))
            } else if r.iterations.len() != c.pso.iterations as usize {
                Some(format!("iterations {}", r.iterations.len()))
            } else if let Some(a) = mesh.alarms.iter().find(|a| !catches_up(a)) {
                Some(format!("alarm {a:?} (of {})", mesh.alarms.len()))
            } else if r.evaluations != expected {
                Some(format!("evaluations {} expected {expected}", r.evaluations))
            } else {
                None
            }
        }
        Err(e) => Some(format!("{e:#}")),
    }
}

/// The smallest script of seed `SEED` that still breaks an invariant (`SEED=3
/// cargo nextest run -p coordinator --test chaos --run-ignored only minimize
/// --no-capture`).
#[test]
#[ignore]
fn minimize() {
    // A shorter script counts only if it breaks the run the same way (a stuck
    // run must not be minimised into one whose script takes every robot out).
    let kind = |why: &str| why.split(':').next().unwrap_or_default().to_string();
    let seen = std::cell::OnceCell::new();
    let fails = |c: &RunConfig, script: &[Scripted]| {
        let why = broken(c, script)?;
        (kind(seen.get_or_init(|| why.clone())) == kind(&why)).then_some(why)
    };
    let seed: u64 = std::env::var("SEED").unwrap().parse().unwrap();
    // JOIN=1: the chaos of a run that robots join.
    let (c, mut script) = run_of(seed, std::env::var("JOIN").is_ok());
    let first = fails(&c, &script).expect("it passes");
    println!("seed {seed}: {first}");
    // Cut the script at the shortest failing prefix, then drop faults one by one.
    let (mut lo, mut hi) = (0, script.len());
    while lo + 1 < hi {
        let mid = (lo + hi) / 2;
        if fails(&c, &script[..mid]).is_some() {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    script.truncate(hi);
    println!("  shortest failing prefix: {hi} faults");
    let mut i = 0;
    while i < script.len() {
        let mut shorter = script.clone();
        shorter.remove(i);
        match fails(&c, &shorter) {
            Some(why) => {
                println!("  without {:?}: still {why}", script[i]);
                script = shorter;
            }
            None => i += 1,
        }
    }
    println!("minimal: {script:?}\n  {:?}", fails(&c, &script));
}

#[test]
fn an_agent_stopped_for_more_than_its_lease_but_less_than_two_notices_it_and_leaves() {
    // Found by the chaos above: stopped for 1.5 or 2 leases, the agent was
    // declared dead and its particles adopted, but it woke without noticing
    // (the limit was two leases). Near the end of the run it then saw every
    // other agent leave, took all 24 particles for its own, and waited for
    // ever for a world that had ended. Mid-run it held particles the others
    // had adopted.
    let c = config(8);
    for (tick, ms) in [(600, 1500), (2387, 1500), (2387, 2000), (2900, 1200)] {
        let what = format!("stopped {ms} ms at tick {tick}");
        let script = [Scripted::Hang {
            robot: 6,
            tick,
            duration: Duration::from_millis(ms),
        }];
        let mesh = run_mesh(&c, &script).unwrap_or_else(|e| panic!("{what}: {e:#}"));
        let why = mesh.left[&6].clone().unwrap_err();
        assert!(why.contains("stopped for"), "{what}: {why}");
        assert_eq!(mesh.held(), (0..24).collect::<Vec<_>>(), "{what}");
        assert_eq!(mesh.outcome.result.iterations.len(), 8, "{what}");
        for r in (0..8u16).filter(|&r| r != 6) {
            assert!(
                mesh.left[&r].is_ok(),
                "{what}: agent {r}: {:?}",
                mesh.left[&r]
            );
        }
    }
}

#[test]
fn a_holder_killed_before_it_hands_a_rejoiners_particles_back_leaves_them_to_the_rejoiner() {
    // Found by the chaos above (seed 3, minimised): robot 5 killed, its
    // particles adopted by agent 6; robot 5 back, agent 6 to hand them back at
    // the end of its step, and killed first. The others counted them as robot
    // 5's already and the rejoiner waited for a hand-back that never came:
    // particles 15 to 17 were held by nobody and the run never ended.
    let c = config(3);
    for kill in [160, 198, 260] {
        let script = [
            Scripted::Kill { robot: 5, tick: 20 },
            Scripted::Rejoin {
                robot: 5,
                tick: 150,
            },
            Scripted::Kill {
                robot: 6,
                tick: kill,
            },
        ];
        let what = format!("{script:?}");
        let mesh = run_mesh(&c, &script).unwrap_or_else(|e| panic!("{what}: {e:#}"));
        assert_eq!(mesh.held(), (0..24).collect::<Vec<_>>(), "{what}");
        assert_eq!(mesh.outcome.result.iterations.len(), 8, "{what}");
        assert_eq!(mesh.finals[&5].particles, vec![15, 16, 17], "{what}");
        assert!(mesh.alarms.is_empty(), "{what}: {:?}", mesh.alarms);
    }
}

#[test]
fn chaos_of_kills_rejoins_leaves_stops_and_world_restarts_holds_each_particle_and_counts_each_evaluation_once(
) {
    // Before the fixes of this file's other tests, seeds 3, 4, 5 and 7 of
    // these never ended (particles held by nobody, or every particle taken by
    // an agent the others had declared dead); seed 10 held some twice. Before
    // each particle's state carried its own count, 18 of seeds 0..20 counted
    // from 12 too few to 36 too many evaluations; before a rejoiner's
    // re-evaluated state won over the hand-back of the same step, an adopter
    // could carry on from the hand-back and lose the re-evaluation.
    for seed in (0..8u64).chain([10]) {
        let c = config(seed);
        let script = chaos(seed, 8, 150, 2500);
        if let Some(why) = broken(&c, &script) {
            panic!("seed {seed}: {why}\n{script:?}");
        }
    }
}

/// The chaos of `seed` in a run of 8 robots that may grow to 10: robots 8 and
/// 9 join at random ticks before 600, and from then on take their part of the
/// faults with the others (killed and brought back, leaving, stopped).
fn joining_chaos(seed: u64, schedule: Schedule) -> (RunConfig, Vec<Scripted>) {
    let mut c = config_of(seed, schedule);
    c.max_robots = Some(10);
    c.validate().unwrap();
    let mut d = Draw(seed ^ 0x5eed);
    let joins = [(8, 40 + d.below(200)), (9, 300 + d.below(200))];
    let mut script: Vec<Scripted> = joins
        .iter()
        .map(|&(robot, tick)| Scripted::Rejoin { robot, tick })
        .collect();
    let joined = |robot: u16, tick: u64| joins.iter().all(|&(r, t)| r != robot || tick > t + 100);
    script.extend(chaos(seed, 10, 150, 2500).into_iter().filter(|f| match *f {
        Scripted::Kill { robot, tick }
        | Scripted::Leave { robot, tick }
        | Scripted::Rejoin { robot, tick }
        | Scripted::Hang { robot, tick, .. } => joined(robot, tick),
        _ => true,
    }));
    (c, script)
}

#[test]
fn chaos_with_two_robots_joining_holds_each_particle_and_counts_each_evaluation_once() {
    // Seeds 0..40 passed here (about 25 s); seed 13 first found a Hang of an
    // agent already stopped (a faster run than the script meant) restarting
    // its pause clock, so that it never noticed: a bug of the test bed, fixed.
    for seed in 0..8u64 {
        let (c, script) = joining_chaos(seed, Schedule::Asynchronous);
        if let Some(why) = broken(&c, &script) {
            panic!("seed {seed}: {why}\n{script:?}");
        }
        // Both came in, and took part in the faults after.
        let mesh = run_mesh(&c, &script).unwrap();
        let m = &mesh.outcome.result.membership;
        for robot in [8, 9] {
            assert!(
                m.iter().any(|e| e.event == "join" && e.robot == robot),
                "seed {seed}: robot {robot} never joined: {m:?}"
            );
        }
        let later = script.iter().skip(2).filter(|f| {
            matches!(f, Scripted::Kill { robot, .. } | Scripted::Leave { robot, .. }
                | Scripted::Hang { robot, .. } if *robot >= 8)
        });
        println!(
            "seed {seed}: {} faults, {} of them on the joiners",
            script.len(),
            later.count()
        );
    }
}

#[test]
fn a_process_back_in_the_run_knows_who_died_left_and_came_back_before_it_started() {
    // Found by `many_seeds` (each script minimised): a process that came back
    // heard none of what happened before it started. It counted agents dead
    // since as live, so that when the last other holder died it named a dead
    // one the adopter and nobody adopted (seed 24: the run never ended); it
    // took every robot it found as one of the start, and named as adopter one
    // that the others passed over as come back too (seed 20); and it had no
    // state of particles published before its return, so it adopted them
    // from their start and lost their evaluations (seed 59). It now takes
    // who is in the run from liveliness and who came back from their `back`
    // tokens, and the holders publish their states again for it.
    use Scripted::{Kill, Leave, Rejoin, WorldRestart};
    let hang = |robot, tick, ms| Scripted::Hang {
        robot,
        tick,
        duration: Duration::from_millis(ms),
    };
    let down = Duration::from_millis;
    let scripts: [(u64, Vec<Scripted>); 3] = [
        (
            24,
            vec![
                Kill {
                    robot: 1,
                    tick: 501,
                },
                Kill {
                    robot: 6,
                    tick: 737,
                },
                Kill {
                    robot: 2,
                    tick: 1010,
                },
                Kill {
                    robot: 0,
                    tick: 1179,
                },
                Kill {
                    robot: 5,
                    tick: 1525,
                },
                hang(4, 1843, 1500),
                Kill {
                    robot: 7,
                    tick: 2062,
                },
                Rejoin {
                    robot: 7,
                    tick: 2083,
                },
                Kill {
                    robot: 3,
                    tick: 2139,
                },
            ],
        ),
        (
            20,
            vec![
                Leave {
                    robot: 1,
                    tick: 369,
                },
                Kill {
                    robot: 0,
                    tick: 527,
                },
                Rejoin {
                    robot: 0,
                    tick: 668,
                },
                hang(5, 830, 3000),
                Kill {
                    robot: 6,
                    tick: 1590,
                },
                Rejoin {
                    robot: 6,
                    tick: 1669,
                },
                hang(4, 1756, 3000),
                Leave {
                    robot: 3,
                    tick: 1759,
                },
                Leave {
                    robot: 7,
                    tick: 1937,
                },
                Leave {
                    robot: 2,
                    tick: 2121,
                },
            ],
        ),
        (
            59,
            vec![
                Kill {
                    robot: 0,
                    tick: 190,
                },
                Rejoin {
                    robot: 0,
                    tick: 293,
                },
                Kill {
                    robot: 5,
                    tick: 418,
                },
                Rejoin {
                    robot: 5,
                    tick: 441,
                },
                Leave {
                    robot: 6,
                    tick: 931,
                },
                hang(0, 1151, 2500),
                WorldRestart {
                    tick: 1332,
                    down: down(300),
                },
                hang(4, 1531, 1500),
                Kill {
                    robot: 1,
                    tick: 1826,
                },
                Rejoin {
                    robot: 1,
                    tick: 1970,
                },
                hang(2, 2198, 1500),
                hang(3, 2315, 2000),
                Kill {
                    robot: 7,
                    tick: 2393,
                },
                Rejoin {
                    robot: 7,
                    tick: 2506,
                },
            ],
        ),
    ];
    for (seed, script) in scripts {
        if let Some(why) = broken(&config(seed), &script) {
            panic!("seed {seed}: {why}\n{script:?}");
        }
    }
}

#[test]
fn the_books_hold_each_particle_once_when_robots_come_back_late_in_the_run_and_the_last_agent_takes_all(
) {
    // Found by `many_seeds` (each script minimised on the code before the
    // fix):
    // - 183 (with joins): agent 2 handed particles back to joiner 8 after
    //   its final report, which still listed them: held twice;
    // - 323: an agent that had handed robot 4's particles back and reported
    //   adopted them when robot 4 left again at once; its report lacked
    //   them: held by nobody;
    // - 205 (with joins): robot 8's process died after its final report
    //   and a new one came back; the world took it back and the coordinator
    //   ended the run without it, so the world failed (every agent gone);
    // - 370 (with joins): the coordinator refused robot 7's new process once
    //   any final report was in, while the world took it back and the
    //   holders handed its particles back: the world failed the same way;
    // - 572: a rejoiner was the last agent and never heard who held most
    //   particles (adopted before it started): it took only some; and its
    //   world ticked for it alone, so the mesh's clock never reached the
    //   timer of the process that would end the wait;
    // - 686: two processes came back while agents that had left were still
    //   in their grace: they counted those in from their tokens, and took
    //   their going for deaths, naming adopters the others never named.
    use Scripted::{Hang, Kill, Leave, Rejoin, WorldRestart};
    let ms = Duration::from_millis;
    let join = |seed| joining_chaos(seed, Schedule::Asynchronous).0;
    let runs: [(RunConfig, Vec<Scripted>); 6] = [
        (
            join(183),
            vec![
                Rejoin {
                    robot: 8,
                    tick: 140,
                },
                Rejoin {
                    robot: 9,
                    tick: 357,
                },
                Kill {
                    robot: 1,
                    tick: 620,
                },
                Rejoin {
                    robot: 1,
                    tick: 725,
                },
                Leave {
                    robot: 0,
                    tick: 780,
                },
                WorldRestart {
                    tick: 887,
                    down: ms(400),
                },
                Leave {
                    robot: 8,
                    tick: 1161,
                },
                Hang {
                    robot: 9,
                    tick: 1216,
                    duration: ms(3000),
                },
                WorldRestart {
                    tick: 1745,
                    down: ms(500),
                },
                Kill {
                    robot: 3,
                    tick: 2002,
                },
                Rejoin {
                    robot: 3,
                    tick: 2145,
                },
                Rejoin {
                    robot: 8,
                    tick: 2244,
                },
            ],
        ),
        (
            config(323),
            vec![
                Kill { robot: 2, tick: 20 },
                Rejoin { robot: 2, tick: 79 },
                WorldRestart {
                    tick: 109,
                    down: ms(200),
                },
                Kill {
                    robot: 5,
                    tick: 261,
                },
                Rejoin {
                    robot: 5,
                    tick: 389,
                },
                WorldRestart {
                    tick: 480,
                    down: ms(100),
                },
                Leave {
                    robot: 3,
                    tick: 569,
                },
                Kill {
                    robot: 1,
                    tick: 960,
                },
                Rejoin {
                    robot: 1,
                    tick: 1029,
                },
                WorldRestart {
                    tick: 1137,
                    down: ms(200),
                },
                Rejoin {
                    robot: 3,
                    tick: 1315,
                },
                Hang {
                    robot: 5,
                    tick: 1435,
                    duration: ms(1500),
                },
                Leave {
                    robot: 4,
                    tick: 1848,
                },
                WorldRestart {
                    tick: 1852,
                    down: ms(500),
                },
                Rejoin {
                    robot: 4,
                    tick: 2232,
                },
                Leave {
                    robot: 4,
                    tick: 2243,
                },
            ],
        ),
        (
            join(205),
            vec![
                Rejoin { robot: 8, tick: 87 },
                Rejoin {
                    robot: 9,
                    tick: 386,
                },
                Kill {
                    robot: 7,
                    tick: 403,
                },
                Kill {
                    robot: 8,
                    tick: 757,
                },
                Rejoin {
                    robot: 8,
                    tick: 879,
                },
                Rejoin {
                    robot: 7,
                    tick: 1160,
                },
                WorldRestart {
                    tick: 1745,
                    down: ms(400),
                },
                Kill {
                    robot: 1,
                    tick: 2100,
                },
                Rejoin {
                    robot: 1,
                    tick: 2241,
                },
                Kill {
                    robot: 8,
                    tick: 2358,
                },
                Rejoin {
                    robot: 8,
                    tick: 2479,
                },
            ],
        ),
        (
            join(370),
            vec![
                Rejoin {
                    robot: 8,
                    tick: 217,
                },
                Rejoin {
                    robot: 9,
                    tick: 329,
                },
                WorldRestart {
                    tick: 426,
                    down: ms(200),
                },
                Leave {
                    robot: 9,
                    tick: 763,
                },
                Kill {
                    robot: 7,
                    tick: 1027,
                },
                Rejoin {
                    robot: 7,
                    tick: 1100,
                },
                WorldRestart {
                    tick: 1287,
                    down: ms(300),
                },
                Kill {
                    robot: 0,
                    tick: 2219,
                },
                Rejoin {
                    robot: 0,
                    tick: 2273,
                },
                Kill {
                    robot: 7,
                    tick: 2287,
                },
                Rejoin {
                    robot: 7,
                    tick: 2385,
                },
                Kill {
                    robot: 7,
                    tick: 2468,
                },
                Rejoin {
                    robot: 7,
                    tick: 2532,
                },
            ],
        ),
        (
            config(572),
            vec![
                Leave { robot: 5, tick: 20 },
                Leave {
                    robot: 3,
                    tick: 549,
                },
                Hang {
                    robot: 0,
                    tick: 572,
                    duration: ms(3000),
                },
                Hang {
                    robot: 4,
                    tick: 1015,
                    duration: ms(1500),
                },
                Hang {
                    robot: 1,
                    tick: 1153,
                    duration: ms(2000),
                },
                Leave {
                    robot: 6,
                    tick: 1416,
                },
                Kill {
                    robot: 7,
                    tick: 1494,
                },
                Rejoin {
                    robot: 7,
                    tick: 1513,
                },
                Kill {
                    robot: 2,
                    tick: 1514,
                },
            ],
        ),
        (
            config(686),
            vec![
                Leave {
                    robot: 7,
                    tick: 1089,
                },
                Leave {
                    robot: 1,
                    tick: 1204,
                },
                Leave {
                    robot: 6,
                    tick: 1458,
                },
                Kill {
                    robot: 2,
                    tick: 1467,
                },
                Leave {
                    robot: 5,
                    tick: 1739,
                },
                Leave {
                    robot: 3,
                    tick: 1767,
                },
                Kill {
                    robot: 4,
                    tick: 2030,
                },
                Rejoin {
                    robot: 4,
                    tick: 2159,
                },
                Kill {
                    robot: 0,
                    tick: 2235,
                },
                Rejoin {
                    robot: 0,
                    tick: 2318,
                },
            ],
        ),
    ];
    for (c, script) in runs {
        if let Some(why) = broken(&c, &script) {
            panic!("seed {}: {why}\n{script:?}", c.seed);
        }
    }
}

#[test]
fn the_synchronous_schedule_takes_the_same_chaos_and_counts_each_evaluation_once() {
    // Rejoins and joins in the synchronous schedule: a holder hands a
    // particle back at the end of its iteration, and the process that came
    // back re-evaluates it as a job of that iteration.
    for seed in 0..8u64 {
        let c = config_of(seed, Schedule::Synchronous);
        let script = chaos(seed, 8, 150, 2500);
        if let Some(why) = broken(&c, &script) {
            panic!("seed {seed}: {why}\n{script:?}");
        }
    }
    for seed in [1u64, 4] {
        let (c, script) = joining_chaos(seed, Schedule::Synchronous);
        if let Some(why) = broken(&c, &script) {
            panic!("seed {seed} with joins: {why}\n{script:?}");
        }
    }
}

#[test]
fn a_synchronous_adopter_that_takes_a_particle_two_iterations_behind_catches_it_up() {
    // Found by the synchronous chaos (seeds 10 and 52, minimised). Seed 10:
    // robot 4 leaves and robot 5 adopts its particles; robot 5 killed, robot
    // 6 adopts all six and is stopped past its lease in the middle of redoing
    // their iteration 5; robot 7, already in iteration 6, takes them from
    // their states after iteration 4. Seed 52: robots 4, 5 and 6 killed one
    // after the other, each before it had redone iteration 1 of the
    // particles it adopted; robot 7, in iteration 2, takes them never
    // evaluated. Before, robot 7 carried them on as if they had done its
    // iteration: nobody published their bests of the iterations they
    // skipped, their neighbours waited for them for ever, and a particle
    // whose neighbour was one of them was held by nobody. Now each catches
    // up, one iteration after the other in slots of its own, and every
    // evaluation is counted once.
    let seed_10 = [
        Scripted::Leave {
            robot: 4,
            tick: 759,
        },
        Scripted::WorldRestart {
            tick: 1318,
            down: Duration::from_millis(200),
        },
        Scripted::Kill {
            robot: 5,
            tick: 2082,
        },
        Scripted::Hang {
            robot: 6,
            tick: 2291,
            duration: Duration::from_secs(2),
        },
    ];
    let seed_52 = [
        Scripted::Kill { robot: 4, tick: 56 },
        Scripted::WorldRestart {
            tick: 226,
            down: Duration::from_millis(500),
        },
        Scripted::Kill {
            robot: 5,
            tick: 335,
        },
        Scripted::Kill {
            robot: 6,
            tick: 559,
        },
    ];
    // And seed 10 with robot 5 back 6 ticks after its kill: the particles of
    // its block are among those robot 7 takes two iterations behind, and go
    // back to robot 5 once they have caught up (they stayed with robot 7, and
    // robot 5 waited for them for ever).
    let mut seed_10_back = seed_10.to_vec();
    seed_10_back.insert(
        3,
        Scripted::Rejoin {
            robot: 5,
            tick: 2088,
        },
    );
    for (seed, script, behind) in [
        (
            10,
            &seed_10[..],
            "after iteration 4 while this agent is in iteration 6",
        ),
        (
            52,
            &seed_52[..],
            "after iteration 0 while this agent is in iteration 2",
        ),
        (
            10,
            &seed_10_back[..],
            "after iteration 4 while this agent is in iteration 6",
        ),
    ] {
        let c = config_of(seed, Schedule::Synchronous);
        let mesh = run_mesh(&c, script).unwrap_or_else(|e| panic!("seed {seed}: {e:#}"));
        assert_eq!(mesh.held(), (0..24).collect::<Vec<_>>(), "seed {seed}");
        let r = &mesh.outcome.result;
        assert_eq!(r.iterations.len(), 8, "seed {seed}");
        let back = handed_back(&mesh) as u64;
        assert_eq!(
            r.evaluations,
            c.pso.evaluations() + back,
            "seed {seed}: each once"
        );
        assert!(!mesh.alarms.is_empty(), "seed {seed}");
        for a in &mesh.alarms {
            assert!(catches_up(a) && a.contains(behind), "seed {seed}: {a}");
        }
    }
}

#[test]
fn a_synchronous_rejoiner_hears_the_best_a_dead_holder_published_before_it_started() {
    // Found by the synchronous chaos (seed 275, minimised): robot 5 killed
    // after it had published the bests of iteration 3 of particles 12 to 14
    // (adopted from robot 4, which left); robot 7 adopts them, done with
    // iteration 3, and robot 5 comes back. Robot 7 published its own bests
    // again for it, but not those of 12 to 14 (it had published none of
    // theirs), and the process that came back waited for ever for the best
    // of 14 to move its particle 15. A holder now also publishes again the
    // newest best heard of each particle it holds.
    let c = config_of(275, Schedule::Synchronous);
    let ms = Duration::from_millis;
    let script = [
        Scripted::WorldRestart {
            tick: 237,
            down: ms(200),
        },
        Scripted::Hang {
            robot: 2,
            tick: 403,
            duration: ms(2000),
        },
        Scripted::Hang {
            robot: 1,
            tick: 530,
            duration: ms(1500),
        },
        Scripted::Hang {
            robot: 6,
            tick: 1198,
            duration: ms(2000),
        },
        Scripted::Leave {
            robot: 4,
            tick: 1392,
        },
        Scripted::Hang {
            robot: 0,
            tick: 1581,
            duration: ms(1500),
        },
        Scripted::Kill {
            robot: 5,
            tick: 2308,
        },
        Scripted::Rejoin {
            robot: 5,
            tick: 2357,
        },
    ];
    if let Some(why) = broken(&c, &script) {
        panic!("{why}");
    }
    let mesh = run_mesh(&c, &script).unwrap();
    assert_eq!(mesh.finals[&5].particles, vec![15, 16, 17]);
}

//! The experiment contract between the coordinator, the world and the agents:
//! the coordinator computes the typed fields once, and each process parses only
//! its own section.

use coordinator::RunConfig;
use robot_agent::config::AgentConfig;
use sim_world::lockstep::world_from_experiment;

fn config() -> RunConfig {
    let mut c = RunConfig {
        robots: 3,
        eval_span_s: 4.0,
        ..RunConfig::default()
    };
    c.pso.population = 7;
    c.pso.iterations = 3;
    c.world.arena_side = 2.0;
    c.world.robot.max_wheel_acceleration = 5.0;
    c.validate().unwrap();
    c
}

#[test]
fn every_process_reads_the_experiment_from_its_own_section() {
    let c = config();
    let e = c.experiment("bus-name");
    assert_eq!(e.run, "bus-name");
    assert_eq!(e.limits, c.limits());
    let (world, seed) = world_from_experiment(&e).unwrap();
    assert_eq!(world, c.world);
    assert_eq!(seed, c.seed);
    let agent = AgentConfig::from_experiment(2, &e).unwrap();
    assert_eq!(agent.pso, c.pso);
    assert_eq!(agent.fitness, c.fitness);
    assert_eq!(agent.eval_ticks, c.eval_ticks());
    assert_eq!(agent.final_evaluations, c.final_evaluations);
    assert_eq!(RunConfig::from_experiment(&e).unwrap(), c);
}

#[test]
fn an_agent_section_without_the_iteration_count_is_an_error_that_names_it() {
    // Before the contract the world read `pso.iterations` from the raw TOML with a
    // default of 0 and then refused every command from iteration 2 on: the run
    // hung with no error. Now the limits are typed, and a section that disagrees
    // with them is refused with the field's name.
    let mut e = config().experiment("r");
    e.agent = e
        .agent
        .lines()
        .filter(|l| !l.starts_with("iterations"))
        .collect::<Vec<_>>()
        .join("\n");
    let err = AgentConfig::from_experiment(0, &e).unwrap_err();
    assert_eq!(err.field, "agent.pso.iterations", "{err}");
    // The world does not read the agents' section at all.
    assert!(world_from_experiment(&e).is_ok());
}

#[test]
fn an_unknown_field_in_a_section_is_refused_by_the_crate_that_owns_it() {
    let mut e = config().experiment("r");
    e.world = format!("wheels = 3\n{}", e.world);
    let err = world_from_experiment(&e).unwrap_err();
    assert!(err.to_string().contains("wheels"), "{err}");
    let mut e = config().experiment("r");
    e.agent = format!("speed = 3\n{}", e.agent);
    let err = AgentConfig::from_experiment(0, &e).unwrap_err();
    assert!(err.to_string().contains("speed"), "{err}");
}

#[test]
fn a_robot_beyond_the_experiments_count_is_refused() {
    let e = config().experiment("r");
    let err = AgentConfig::from_experiment(3, &e).unwrap_err();
    assert_eq!(err.field, "robots");
}

#[test]
fn a_world_section_whose_top_speed_differs_from_the_limits_is_refused() {
    let mut e = config().experiment("r");
    e.limits.max_wheel_speed = 0.3;
    assert_eq!(
        world_from_experiment(&e).unwrap_err().field,
        "robot.max_wheel_speed"
    );
    assert_eq!(
        AgentConfig::from_experiment(0, &e).unwrap_err().field,
        "agent.max_wheel_speed"
    );
}

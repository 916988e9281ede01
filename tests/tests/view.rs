//! `coordinator view` in a real browser during a real distributed run: the page
//! (headless chromium, driven through chromedriver) shows one robot per robot
//! with positions that change, the learning curve with points, and, after an
//! agent is killed, that robot dead and the fault listed. A screenshot is kept
//! under the target folder (`target/tmp/view-*.png`), not in the repository.
//!
//! Without chromium and chromedriver the test says so and passes, unless
//! `SWARM_REQUIRE_BROWSER=1` (set by `.ci/run`, which installs them).

use std::process::Command;
use std::time::Duration;

use e2e::browser::Browser;
use e2e::*;

const ROBOTS: usize = 4;

/// One browser at a time: two headless chromiums starting together on a
/// loaded 2-core machine made chromedriver reset the session request.
static ONE_BROWSER: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn browser(profile: &std::path::Path) -> Option<Browser> {
    match Browser::start(profile) {
        Ok(b) => Some(b),
        Err(why) if std::env::var_os("SWARM_REQUIRE_BROWSER").is_some() => {
            panic!("SWARM_REQUIRE_BROWSER is set but the browser cannot start: {why}")
        }
        Err(why) => {
            eprintln!("skipped: {why}");
            None
        }
    }
}

/// Every robot element's (id, x, y, alive) as the page has drawn them.
const ROBOTS_JS: &str = "[...document.querySelectorAll('#bodies .robot')].map(g => \
     [Number(g.dataset.id), Number(g.dataset.x), Number(g.dataset.y), g.dataset.alive === 'true'])";

/// `coordinator view` of run `run` on a free port, named `view`: it serves
/// until it is stopped.
fn viewer(run: &str, endpoint: &str, dir: &std::path::Path) -> Proc {
    let listen = format!("127.0.0.1:{}", free_port());
    let mut view = spawn(
        "coordinator",
        "view",
        &strings(&[
            "view",
            "--run",
            run,
            "--connect",
            endpoint,
            "--listen",
            &listen,
        ]),
        dir,
    );
    view.expect = Expect::Anything;
    view
}

#[test]
fn the_live_view_shows_the_robots_driving_the_curve_rising_and_a_killed_agent_dead() {
    let _one = ONE_BROWSER.lock().unwrap_or_else(|p| p.into_inner());
    let dir = temp("view");
    let Some(browser) = browser(&dir.join("chromium")) else {
        return;
    };
    let run = "view1";
    let (mut procs, endpoint) = swarm(run, ROBOTS, &dir);
    procs.0.push(viewer(run, &endpoint, &dir));
    let out = dir.join("out");
    // Long enough to watch (about 40 slots of 20 s simulated).
    let mut args = run_args(ROBOTS, 8, 10, 20.0, &out);
    args.extend(zenoh_args(run, &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, &dir));
    let url = wait_for_event(&procs.get("view").out, "view", Duration::from_secs(30))["url"]
        .as_str()
        .unwrap()
        .to_string();
    browser.goto(&url).unwrap();

    // One robot element per robot, and the curve with a point.
    browser
        .wait_for(
            &format!(
                "return document.querySelectorAll('#bodies .robot').length === {ROBOTS} && \
                 document.querySelectorAll('#points .point').length >= 1"
            ),
            Duration::from_secs(90),
        )
        .unwrap();
    let first = browser.eval(&format!("return {ROBOTS_JS}")).unwrap();
    // Positions change between two reads: the robots drive.
    let moved = browser
        .wait_for(
            &format!(
                "const before = {first}; const now = ({ROBOTS_JS}); \
                 return now.filter((r, i) => Math.hypot(r[1] - before[i][1], r[2] - before[i][2]) > 0.005).length"
            ),
            Duration::from_secs(30),
        )
        .unwrap();
    assert!(moved.as_u64().unwrap() >= 1, "no robot moved: {first}");
    let ids: Vec<u64> = first
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r[0].as_u64().unwrap())
        .collect();
    assert_eq!(ids, (0..ROBOTS as u64).collect::<Vec<_>>());
    // The table has a row per robot with its state.
    let states = browser
        .eval("return [...document.querySelectorAll('#robots tbody tr')].map(tr => tr.children[2].textContent)")
        .unwrap();
    assert_eq!(states.as_array().unwrap().len(), ROBOTS, "{states}");

    // Kill an agent: the page marks its robot dead and lists the fault.
    procs.get("agent-3").kill();
    browser
        .wait_for(
            "const g = document.getElementById('robot-3'); \
             const row = document.getElementById('row-3'); \
             const faults = [...document.querySelectorAll('#faults li')].map(li => li.textContent); \
             return g.dataset.alive === 'false' && row.className === 'dead' && \
                    faults.some(f => f.includes('agent 3 lost'))",
            Duration::from_secs(30),
        )
        .unwrap();
    // Its particles move: another agent's status lists them.
    browser
        .wait_for(
            "const held = [...document.querySelectorAll('#robots tbody tr')] \
                 .filter(tr => tr.id !== 'row-3').map(tr => tr.children[6].textContent.split(' ').map(Number)); \
             return held.some(ps => ps.includes(6) && ps.includes(7))",
            Duration::from_secs(60),
        )
        .unwrap();
    let curve = browser
        .eval("return document.querySelectorAll('#points .point').length")
        .unwrap();
    let shot = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-4-robots.png");
    browser.screenshot(&shot).unwrap();
    let png = std::fs::read(&shot).unwrap();
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
    eprintln!(
        "screenshot: {} ({} bytes); curve points {curve}",
        shot.display(),
        png.len()
    );

    // The run completes undisturbed by its viewer.
    for name in ["world", "agent-0", "agent-1", "agent-2", "coordinator"] {
        let p = procs.get(name);
        let status = p.wait(Duration::from_secs(240));
        let log = std::fs::read_to_string(&p.log).unwrap_or_default();
        assert!(status.success(), "{name} exited with {status}:\n{log}");
    }
    let z = summary(&out);
    assert_eq!(held(&z), (0..8).collect::<Vec<_>>());
    // The page shows the whole curve.
    let rows = z["iterations"].as_u64().unwrap_or(10);
    browser
        .wait_for(
            &format!("return document.querySelectorAll('#points .point').length === {rows}"),
            Duration::from_secs(10),
        )
        .unwrap();
}

#[test]
fn the_live_view_shows_a_robot_that_left_as_away_and_its_return() {
    let _one = ONE_BROWSER.lock().unwrap_or_else(|p| p.into_inner());
    let dir = temp("view-away");
    let Some(browser) = browser(&dir.join("chromium")) else {
        return;
    };
    let run = "view2";
    let (mut procs, endpoint) = swarm(run, ROBOTS, &dir);
    procs.0.push(viewer(run, &endpoint, &dir));
    let mut args = run_args(ROBOTS, 8, 10, 20.0, &dir.join("out"));
    args.extend(strings(&["--schedule", "asynchronous"]));
    args.extend(zenoh_args(run, &endpoint));
    let mut coordinator = spawn("coordinator", "coordinator", &args, &dir);
    coordinator.expect = Expect::Anything; // stopped once the page has been seen
    procs.0.push(coordinator);
    let url = wait_for_event(&procs.get("view").out, "view", Duration::from_secs(30))["url"]
        .as_str()
        .unwrap()
        .to_string();
    browser.goto(&url).unwrap();
    browser
        .wait_for(
            "const row = document.getElementById('row-2'); \
             return row !== null && row.children[1].textContent === 'alive' && \
                    Number(row.children[3].textContent) >= 2",
            Duration::from_secs(90),
        )
        .unwrap();
    // SIGTERM: a planned leave. The robot is away, not dead.
    let agent = procs.get("agent-2");
    let pid = agent.pid().to_string();
    agent.expect = Expect::Anything;
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let status = procs.get("agent-2").wait(Duration::from_secs(30));
    assert_eq!(status.code(), Some(3), "the status of a planned leave");
    browser
        .wait_for(
            "const g = document.getElementById('robot-2'); \
             const row = document.getElementById('row-2'); \
             return g.dataset.away === 'true' && row.className === 'away' && \
                    row.children[1].textContent === 'away' && \
                    document.getElementById('summary').textContent.includes('1 away')",
            Duration::from_secs(30),
        )
        .unwrap();
    // A new process brings it back.
    let mut again = spawn(
        "robot-agent",
        "agent-2-again",
        &strings(&[
            "--run",
            run,
            "--id",
            "2",
            "--connect",
            &endpoint,
            "--rejoin",
        ]),
        &dir,
    );
    again.expect = Expect::Anything;
    procs.0.push(again);
    browser
        .wait_for(
            "const g = document.getElementById('robot-2'); \
             const row = document.getElementById('row-2'); \
             return g.dataset.away === 'false' && g.dataset.alive === 'true' && \
                    row.children[1].textContent === 'alive' && \
                    row.children[6].textContent.split(' ').map(Number).includes(4)",
            Duration::from_secs(60),
        )
        .unwrap();
    let shot = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-away.png");
    browser.screenshot(&shot).unwrap();
}

#[test]
fn the_live_view_joins_the_robots_that_hear_each_other_and_shows_the_neighbourhoods() {
    let _one = ONE_BROWSER.lock().unwrap_or_else(|p| p.into_inner());
    let dir = temp("view-radio");
    let Some(browser) = browser(&dir.join("chromium")) else {
        return;
    };
    let run = "view3";
    let (mut procs, endpoint) = swarm(run, ROBOTS, &dir);
    procs.0.push(viewer(run, &endpoint, &dir));
    let range = 0.5;
    let mut args = run_args(ROBOTS, 8, 10, 20.0, &dir.join("out"));
    args.extend(strings(&[
        "--schedule",
        "asynchronous",
        "--topology",
        "range",
        "--radio-range",
        &range.to_string(),
    ]));
    args.extend(zenoh_args(run, &endpoint));
    let mut coordinator = spawn("coordinator", "coordinator", &args, &dir);
    coordinator.expect = Expect::Anything; // stopped once the page has been seen
    procs.0.push(coordinator);
    let url = wait_for_event(&procs.get("view").out, "view", Duration::from_secs(30))["url"]
        .as_str()
        .unwrap()
        .to_string();
    browser.goto(&url).unwrap();
    // Lines come and go as the robots drive: wait for one, and read every
    // line with both ends' robots from the same frame.
    let lines = browser
        .wait_for(
            "const lines = [...document.querySelectorAll('#radio line')]; \
             if (lines.length === 0) return null; \
             return lines.map(l => [l.dataset.pair, Number(l.getAttribute('x1')), Number(l.getAttribute('y1')), \
                                    Number(l.getAttribute('x2')), Number(l.getAttribute('y2'))])",
            Duration::from_secs(90),
        )
        .unwrap();
    for l in lines.as_array().unwrap() {
        let d = (l[3].as_f64().unwrap() - l[1].as_f64().unwrap())
            .hypot(l[4].as_f64().unwrap() - l[2].as_f64().unwrap());
        assert!(
            d <= range + 1e-9,
            "a line between robots {} m apart: {l}",
            d
        );
    }
    assert_eq!(
        browser
            .eval("return document.getElementById('radio').dataset.range")
            .unwrap(),
        "0.5"
    );
    // Once particles moved, each robot's row lists their neighbourhood sizes.
    let sizes = browser
        .wait_for(
            "const cells = [...document.querySelectorAll('#robots tbody tr')].map(tr => tr.children[7].textContent); \
             return cells.some(c => c !== '–') ? cells : null",
            Duration::from_secs(90),
        )
        .unwrap();
    for cell in sizes.as_array().unwrap() {
        for pair in cell.as_str().unwrap().split(' ').filter(|c| *c != "–") {
            let (_, size) = pair.split_once(':').unwrap();
            let size: u32 = size.parse().unwrap();
            assert!((1..=8).contains(&size), "{sizes}");
        }
    }
    let shot = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-radio.png");
    browser.screenshot(&shot).unwrap();
    eprintln!("screenshot: {}", shot.display());
}

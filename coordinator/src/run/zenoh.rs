//! The zenoh transport of `coordinator run` and `coordinator attach` (the edge):
//! hands out the experiment through a queryable, moves the agents' reports and
//! every process's liveliness into the [`Follower`], and tells the agents when
//! their results are collected. It never moves a particle, so learning goes on
//! without it; `attach` picks a run up from the agents' histories.

use std::time::Duration;

use anyhow::bail;
use protocol::keys::{self, pattern, Role};
use protocol::{encode, FinalReport, History, IterationReport};
use tokio::sync::mpsc::UnboundedReceiver;

use crate::run::config::RunConfig;
pub use crate::run::follower::Outcome;
use crate::run::follower::{Follower, Note, Stall};
use crate::run::result::Progress;
use crate::run::rows::{curve_row, IterationRow};
use protocol::telemetry::{FaultEvent, TELEMETRY_VERSION};

/// Writes how a run ended ([`Saver`]).
pub type Save<'a> = &'a dyn Saver;

/// What a run over zenoh writes when it ends (`run` and `attach`).
pub trait Saver {
    /// The run is over: its outcome. It is called before the agents are told
    /// their results are collected (after which they leave), so a coordinator
    /// that dies before it has written anything leaves the agents waiting for
    /// `attach`.
    fn finished(&self, config: &RunConfig, outcome: &Outcome) -> anyhow::Result<()>;
    /// The run stalled (it then ends with `stall` as its error): what it
    /// waited for, after the iterations of `rows`.
    fn stalled(&self, config: &RunConfig, stall: &Stall, rows: &[IterationRow]);
}

/// Follows the run to its end; a stall is handed to `save` before it ends
/// the run.
async fn follow_saving(
    edge: &mut Edge<'_>,
    follower: &mut Follower,
    progress: &dyn Progress,
    config: &RunConfig,
    stall: StallAfter,
    save: Save<'_>,
) -> anyhow::Result<()> {
    let followed = edge.follow(follower, progress, stall.bound(config)).await;
    if let Some(s) = followed
        .as_ref()
        .err()
        .and_then(|e| e.downcast_ref::<Stall>())
    {
        save.stalled(config, s, &follower.rows());
    }
    followed
}

/// The coordinator's session for running `config` (validated) as run `run`:
/// secured if `zargs` says so (and then only with certificates for enough
/// robots), listening where the agents look for a world when the robots are
/// real bodies (there is no world: the coordinator is the meeting point).
pub async fn open(
    config: &RunConfig,
    run: &str,
    zargs: &bus::ZenohArgs,
) -> anyhow::Result<bus::zenoh::Session> {
    let zargs = &zargs.member(run, bus::secure::Identity::Coordinator);
    if let Some(m) = zargs.secured()? {
        let manifest = bus::secure::check(&m)?;
        if (manifest.robots as usize) < config.max_robots() {
            anyhow::bail!(
                "the certificates in {} are for {} robots, the run may hold {}: make them with \
                 `coordinator certs --run {run} --robots {}`",
                m.dir.display(),
                manifest.robots,
                config.max_robots(),
                config.max_robots()
            );
        }
    }
    if config.body.kind.needs_world() {
        bus::open(zargs, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await
    } else {
        bus::open(zargs, &[bus::WORLD_ENDPOINT], &[]).await
    }
}

/// The coordinator's session for attaching to run `run`.
pub async fn open_attach(run: &str, zargs: &bus::ZenohArgs) -> anyhow::Result<bus::zenoh::Session> {
    let zargs = &zargs.member(run, bus::secure::Identity::Coordinator);
    bus::open(zargs, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await
}

/// How long a run may go without a report before it ends as a stall
/// ([`crate::run::follower::Stall`], the error then): `Default` is
/// [`crate::run::follower::default_stall_after`] of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StallAfter {
    /// Ten times an iteration's simulated time, at least a minute.
    Default,
    /// Never: the run waits as long as it takes.
    Never,
    /// After this long.
    After(Duration),
}

impl StallAfter {
    /// `--stall-after SECONDS`: none given, the default; 0, never.
    pub fn from_flag(seconds: Option<f64>) -> anyhow::Result<StallAfter> {
        match seconds {
            None => Ok(StallAfter::Default),
            Some(0.0) => Ok(StallAfter::Never),
            Some(s) if s.is_finite() && s > 0.0 => {
                Ok(StallAfter::After(Duration::from_secs_f64(s)))
            }
            Some(s) => bail!("`--stall-after` must be a number of seconds ≥ 0 (0: never), got {s}"),
        }
    }

    fn bound(self, config: &RunConfig) -> Option<Duration> {
        match self {
            StallAfter::Default => Some(crate::run::follower::default_stall_after(config)),
            StallAfter::Never => None,
            StallAfter::After(d) => Some(d),
        }
    }
}

/// Runs `config` (validated) over `session` (from [`open`]) as run `run`;
/// `save` writes the results. The caller may feed the same session to a live
/// view. A run with no report for `stall` ends with the error
/// [`crate::run::follower::Stall`], which says what it waited for.
pub async fn run_zenoh(
    session: &bus::zenoh::Session,
    config: &RunConfig,
    run: &str,
    patience: Duration,
    stall: StallAfter,
    progress: &dyn Progress,
    save: Save<'_>,
) -> anyhow::Result<Outcome> {
    let mut edge = Edge::open(session, run, config.limits()).await?;
    let experiment = encode(&config.experiment(run));
    let _queryable =
        bus::serve(session, keys::config(run), move || vec![experiment.clone()]).await?;
    let _token = coordinator_token(session, run).await?;
    let mut follower = Follower::new(config, edge.now()).patient(patience);
    // Wait for the world and every agent.
    while let Some(deadline) = follower.poll_timeout() {
        let sleep = tokio::time::sleep_until(edge.clock + deadline);
        tokio::select! {
            Some((key, up)) = edge.alive.recv() => edge.alive_changed(&mut follower, &key, up),
            _ = sleep => if let Err(e) = follower.on_timer(edge.now()) {
                bail!(
                    "{e}; start `sim-world --run {run}` and `robot-agent --run {run} --id K` for \
                     each robot (launch/spawn.sh does it)"
                );
            },
        }
    }
    follow_saving(&mut edge, &mut follower, progress, config, stall, save).await?;
    let outcome = edge.outcome(&follower, config)?;
    save.finished(config, &outcome)?;
    edge.release(&mut follower).await;
    Ok(outcome)
}

/// Re-attaches to run `run`, whose coordinator died, over `session` (from
/// [`open_attach`]): takes the experiment and every report so far from the
/// agents, follows the run to its end and builds the result as [`run_zenoh`]
/// would have; `save` writes it. Returns the run's configuration too.
pub async fn attach_zenoh(
    session: &bus::zenoh::Session,
    run: &str,
    patience: Duration,
    stall: StallAfter,
    progress: &dyn Progress,
    save: Save<'_>,
) -> anyhow::Result<(RunConfig, Outcome)> {
    let experiment = bus::fetch_experiment(session, run, patience)
        .await
        .map_err(|_| {
            anyhow::anyhow!(
                "no agent of run `{run}` answered within {} s: is the run still going (finished agents \
                 wait `--linger` s for a coordinator), and does --connect reach its world?",
                patience.as_secs()
            )
        })?;
    let config = RunConfig::from_experiment(&experiment)?;
    let mut edge = Edge::open(session, run, experiment.limits).await?;
    let bytes = encode(&experiment);
    let _queryable = bus::serve(session, keys::config(run), move || vec![bytes.clone()]).await?;
    let _token = coordinator_token(session, run).await?;
    let mut follower = Follower::new(&config, edge.now());
    // Let the mesh form (peers do not relay: we hear an agent only over a direct
    // link), so that every live agent's token and history reach us.
    let settle = Duration::from_millis(1500);
    while let Ok(Some((key, up))) = tokio::time::timeout(settle, edge.alive.recv()).await {
        edge.alive_changed(&mut follower, &key, up);
    }
    let mut histories = Vec::new();
    for sample in bus::query_all(session, &pattern::histories(run), Duration::from_secs(2)).await? {
        if let Some(h) = edge.inbox.take::<History>(&sample) {
            histories.push(h);
        }
    }
    let answered = histories.len();
    follower.attach(histories);
    if follower.nobody() {
        bail!("no agent of run `{run}` answered: is it still running, and is --connect right?");
    }
    tracing::info!(
        live = follower.live(),
        histories = answered,
        reports = follower.reports().len(),
        "attached"
    );
    follow_saving(&mut edge, &mut follower, progress, &config, stall, save).await?;
    let outcome = edge.outcome(&follower, &config)?;
    save.finished(&config, &outcome)?;
    edge.release(&mut follower).await;
    Ok((config, outcome))
}

async fn coordinator_token(
    session: &bus::zenoh::Session,
    run: &str,
) -> anyhow::Result<bus::zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(keys::alive(run, Role::Coordinator, 0))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// The coordinator's subscriptions, its inbox and its clock.
struct Edge<'a> {
    session: &'a bus::zenoh::Session,
    run: String,
    inbox: bus::Inbox,
    clock: tokio::time::Instant,
    _subscribers: Vec<bus::zenoh::pubsub::Subscriber<()>>,
    /// Telemetry: the learning curve and the faults, for outside clients.
    curve: bus::Telemetry,
    faults: bus::Telemetry,
    best_so_far: f64,
    pending_faults: Vec<FaultEvent>,
    reports: UnboundedReceiver<bus::Received>,
    finals: UnboundedReceiver<bus::Received>,
    leaves: UnboundedReceiver<bus::Received>,
    joins: UnboundedReceiver<bus::Received>,
    alive: UnboundedReceiver<bus::Alive>,
}

impl<'a> Edge<'a> {
    async fn open(
        session: &'a bus::zenoh::Session,
        run: &str,
        limits: protocol::Limits,
    ) -> anyhow::Result<Edge<'a>> {
        let (r, reports) = bus::subscribe(session, &pattern::reports(run)).await?;
        let (f, finals) = bus::subscribe(session, &pattern::finals(run)).await?;
        let (a, alive) = bus::watch(session, &pattern::alive(run)).await?;
        let (l, leaves) = bus::subscribe(session, &pattern::leaves(run)).await?;
        let (j, joins) = bus::subscribe(session, &pattern::joins(run)).await?;
        Ok(Edge {
            session,
            run: run.to_string(),
            inbox: bus::Inbox::new(run, limits),
            clock: tokio::time::Instant::now(),
            _subscribers: vec![r, f, a, l, j],
            curve: bus::Telemetry::declare(session, keys::telemetry::iteration(run)).await?,
            faults: bus::Telemetry::declare(session, keys::telemetry::fault(run)).await?,
            best_so_far: f64::NEG_INFINITY,
            pending_faults: Vec::new(),
            reports,
            finals,
            leaves,
            joins,
            alive,
        })
    }

    fn now(&self) -> Duration {
        self.clock.elapsed()
    }

    fn alive_changed(&mut self, follower: &mut Follower, key: &str, up: bool) {
        let Some((role, id)) = self.inbox.alive(key) else {
            return;
        };
        let notes = follower.on_alive(role, id, up, self.now());
        self.tell(notes);
    }

    /// Logs the follower's notes and queues them as fault telemetry.
    fn tell(&mut self, notes: Vec<Note>) {
        for note in notes {
            let (kind, robot, detail) = match note {
                Note::WorldLost => (
                    "world_lost",
                    None,
                    "world lost: the agents pause until it is back".to_string(),
                ),
                Note::WorldBack(s) => ("world_back", None, format!("world back after {s:.1} s")),
                Note::AgentLost(r) => ("agent_lost", Some(r), format!("agent {r} lost")),
                Note::DeadReappeared(r) => (
                    "dead_reappeared",
                    Some(r),
                    format!(
                        "agent {r} reappeared after it was declared dead, with no notice of coming \
                         back: its particles are adopted; ignored unless its reports say it rejoined \
                         (start it with --rejoin to bring its robot back)"
                    ),
                ),
                Note::Left(r, tick, ps) => (
                    "agent_left",
                    Some(r),
                    format!("agent {r} left the run at tick {tick} (a planned leave); its particles {ps:?} are adopted"),
                ),
                Note::Rejoining(r) => (
                    "agent_rejoining",
                    Some(r),
                    format!("agent {r} is coming back into the run; its particles will be handed back"),
                ),
                Note::Joining(r) => (
                    "agent_joining",
                    Some(r),
                    format!("agent {r} joins the run (it was not in its start); particles will be handed to it"),
                ),
                Note::RejoinRefused(r, why) => ("rejoin_refused", Some(r), why),
            };
            match kind {
                "world_back" => tracing::info!("{detail}"),
                _ => tracing::warn!(robot, "{detail}"),
            }
            self.pending_faults.push(FaultEvent {
                v: TELEMETRY_VERSION,
                source: "coordinator".into(),
                kind: kind.into(),
                robot: robot.map(|r| r as protocol::RobotId),
                detail,
            });
        }
    }

    /// Sends the faults seen since the last call.
    async fn flush_faults(&mut self) {
        for fault in std::mem::take(&mut self.pending_faults) {
            self.faults.send_always(&fault).await;
        }
    }

    /// Shows the iterations completed since the last call, and sends them as
    /// telemetry.
    async fn catch_up(&mut self, follower: &mut Follower, progress: &dyn Progress) {
        for row in follower.new_rows() {
            progress.advance(follower.slots_per_iteration());
            progress.iteration(&row);
            let curve = curve_row(&row, self.best_so_far, follower.reports());
            self.best_so_far = curve.best_so_far;
            self.curve.send(&curve).await;
        }
    }

    /// Follows reports and liveliness until every live agent has reported its end.
    async fn follow(
        &mut self,
        follower: &mut Follower,
        progress: &dyn Progress,
        stall: Option<Duration>,
    ) -> anyhow::Result<()> {
        progress.start(follower.total_slots(), "slots");
        self.catch_up(follower, progress).await;
        // The last progress: how far, and when.
        let mut last = (follower.progress(), self.now());
        while !follower.is_over() {
            if follower.all_gone() {
                bail!("every agent is gone before the end of the run");
            }
            if follower.progress() != last.0 {
                last = (follower.progress(), self.now());
            }
            let stalled = stall.map(|d| self.clock + last.1 + d);
            let sleep = tokio::time::sleep_until(stalled.unwrap_or_else(tokio::time::Instant::now));
            tokio::select! {
                _ = sleep, if stalled.is_some() => {
                    let bound = stall.expect("checked");
                    let s = follower.stall(self.now().saturating_sub(last.1), bound);
                    progress.finish();
                    return Err(s.into());
                }
                Some(sample) = self.reports.recv() => {
                    if let Some(r) = self.inbox.take::<IterationReport>(&sample) {
                        let notes = follower.on_report(r);
                        self.tell(notes);
                        self.catch_up(follower, progress).await;
                    }
                }
                Some(sample) = self.finals.recv() => {
                    if let Some(fin) = self.inbox.take::<FinalReport>(&sample) {
                        follower.on_final(fin);
                    }
                }
                Some((key, up)) = self.alive.recv() => self.alive_changed(follower, &key, up),
                Some(sample) = self.leaves.recv() => {
                    if let Some(l) = self.inbox.take::<protocol::Leaving>(&sample) {
                        let notes = follower.on_leaving(&l, self.now());
                        self.tell(notes);
                    }
                }
                Some(sample) = self.joins.recv() => {
                    if let Some(j) = self.inbox.take::<protocol::Joining>(&sample) {
                        let notes = follower.on_joining(&j, self.now());
                        self.tell(notes);
                    }
                }
            }
            self.flush_faults().await;
        }
        progress.finish();
        Ok(())
    }

    fn outcome(&self, follower: &Follower, config: &RunConfig) -> anyhow::Result<Outcome> {
        let mut o = follower.outcome(config, self.now())?;
        o.dropped += self.inbox.drops().total();
        Ok(o)
    }

    /// Tells the agents their results are collected, again every 300 ms until
    /// they have left (at most 5 s: a finished agent leaves on its own later).
    async fn release(&mut self, follower: &mut Follower) {
        let done = encode(&follower.collected());
        let key = keys::collected(&self.run);
        let deadline = self.now() + Duration::from_secs(5);
        let mut again = tokio::time::interval(Duration::from_millis(300));
        while follower.live() > 0 && self.now() < deadline {
            tokio::select! {
                _ = again.tick() => { let _ = bus::put(self.session, key.clone(), done.clone()).await; }
                Some((k, up)) = self.alive.recv() => self.alive_changed(follower, &k, up),
            }
            self.flush_faults().await;
        }
    }
}

/// `coordinator leave`: asks robot `robot`'s agent in run `run` to leave as a
/// planned leave (as SIGTERM does) and waits for its leaving notice, asking
/// again every second (the agent acts on the first request only), within
/// `patience`. The notice; an error that says what was missing if the run, the
/// robot or its agent did not answer.
pub async fn ask_to_leave(
    session: &bus::zenoh::Session,
    run: &str,
    robot: protocol::RobotId,
    patience: Duration,
) -> anyhow::Result<protocol::Leaving> {
    let deadline = tokio::time::Instant::now() + patience;
    let experiment = bus::fetch_experiment(session, run, patience).await?;
    if robot >= experiment.robots {
        bail!(
            "run `{run}` has {} robots (ids 0 to {}): there is no robot {robot}",
            experiment.robots,
            experiment.robots - 1
        );
    }
    let inbox = bus::Inbox::new(run, experiment.limits);
    let (_notice_sub, mut notices) = bus::subscribe(session, &keys::leave(run, robot)).await?;
    let (_alive_sub, mut alive) =
        bus::watch(session, &keys::alive(run, Role::Agent, robot as u32)).await?;
    // Its token says it is there and that our link to it is up (peers do not
    // relay: the request must go to it directly).
    loop {
        tokio::select! {
            Some((_, up)) = alive.recv() => if up { break },
            _ = tokio::time::sleep_until(deadline) => bail!(
                "agent {robot} of run `{run}` is not on the bus (no liveliness token within {} s): \
                 it has left or died; `robot-agent --run {run} --id {robot} --rejoin` brings it back",
                patience.as_secs()
            ),
        }
    }
    let request = encode(&protocol::LeaveRequest { robot });
    let mut every = tokio::time::interval(Duration::from_secs(1));
    // Once the process we asked is off the bus, it is never asked again: a
    // new process of the robot (a rejoin) is not the one this command meant.
    let mut gone = false;
    let mut deadline = deadline;
    loop {
        tokio::select! {
            _ = every.tick(), if !gone => {
                bus::put(session, keys::leave_request(run, robot), request.clone()).await?
            }
            Some(sample) = notices.recv() => if let Some(l) = inbox.take::<protocol::Leaving>(&sample) {
                return Ok(l);
            },
            Some((_, up)) = alive.recv(), if !gone => if !up {
                gone = true;
                deadline = deadline.min(tokio::time::Instant::now() + LEAVE_NOTICE_GRACE);
            },
            _ = tokio::time::sleep_until(deadline) => if gone {
                bail!(
                    "agent {robot} of run `{run}` went off the bus after being asked, but its \
                     leaving notice did not reach this command within {} s: it left or died, \
                     and the run's summary.json says which",
                    LEAVE_NOTICE_GRACE.as_secs()
                )
            } else {
                bail!(
                    "agent {robot} of run `{run}` sent no leaving notice within {} s of being asked \
                     (a secured run takes the request only from the coordinator's certificate)",
                    patience.as_secs()
                )
            },
        }
    }
}

/// How long `coordinator leave` still waits for the notice once the agent it
/// asked is off the bus (the notice goes out before the agent leaves, but on
/// its own link and queue).
const LEAVE_NOTICE_GRACE: Duration = Duration::from_secs(3);

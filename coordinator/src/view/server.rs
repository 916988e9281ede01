//! The web server of `coordinator view` (axum on the process's tokio) and the
//! zenoh feed into its [`Hub`].
//!
//! - `GET /`: the page (`index.html`, with `view.js` and `view.css`), embedded.
//! - `GET /events`: server-sent events: first the [`Hub`]'s snapshot, then
//!   every update, each an SSE event named by its kind (`hello`, `alive`,
//!   `arena`, `agent`, `iteration`, `fault`) with the JSON as its data.
//! - `GET /state`: the snapshot as one JSON document (for scripts and tests).

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::Context;
use axum::extract::State;
use axum::http::header;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::stream::{self, StreamExt};
use protocol::keys::{self, Key};
use tokio::sync::broadcast::error::RecvError;

use super::{Hub, Snapshot, Update};

const INDEX: &str = include_str!("index.html");
const SCRIPT: &str = include_str!("view.js");
const STYLE: &str = include_str!("view.css");

/// The app serving `hub`.
pub fn app(hub: Arc<Hub>) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX) }))
        .route(
            "/view.js",
            get(|| async { ([(header::CONTENT_TYPE, "text/javascript")], SCRIPT) }),
        )
        .route(
            "/view.css",
            get(|| async { ([(header::CONTENT_TYPE, "text/css")], STYLE) }),
        )
        .route("/events", get(events))
        .route("/state", get(state))
        .with_state(hub)
}

async fn state(State(hub): State<Arc<Hub>>) -> Json<Snapshot> {
    Json(hub.snapshot())
}

fn event(u: &Update) -> Event {
    Event::default().event(u.kind).data(u.data.to_string())
}

async fn events(State(hub): State<Arc<Hub>>) -> impl IntoResponse {
    let (first, rx) = hub.join();
    let live = stream::unfold(rx, |mut rx| async move {
        loop {
            match rx.recv().await {
                Ok(u) => return Some((event(&u), rx)),
                // A slow page misses updates rather than holding anyone up;
                // the next arena and statuses replace what it missed.
                Err(RecvError::Lagged(_)) => continue,
                Err(RecvError::Closed) => return None,
            }
        }
    });
    let all = stream::iter(first.iter().map(event).collect::<Vec<_>>())
        .chain(live)
        .map(Ok::<_, Infallible>);
    Sse::new(all).keep_alive(KeepAlive::default())
}

/// Binds `listen` (port 0 picks a free one) and returns the address bound and
/// the server, to be awaited.
pub async fn bind(
    hub: Arc<Hub>,
    listen: SocketAddr,
) -> anyhow::Result<(
    SocketAddr,
    impl std::future::Future<Output = anyhow::Result<()>>,
)> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("listening on {listen} for the view"))?;
    let bound = listener.local_addr()?;
    let serve = async move {
        axum::serve(listener, app(hub))
            .await
            .context("serving the view")
    };
    Ok((bound, serve))
}

/// Feeds `hub` from the session: the run's telemetry and its liveliness tokens.
/// Keep the subscribers for as long as the feed should run.
pub async fn feed(
    session: &bus::zenoh::Session,
    hub: Arc<Hub>,
) -> anyhow::Result<Vec<bus::zenoh::pubsub::Subscriber<()>>> {
    let run = hub.run().to_string();
    let sink = hub.clone();
    let telemetry = session
        .declare_subscriber(keys::telemetry::all(&run))
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            if let Err(e) = sink.telemetry(s.key_expr().as_str(), &bytes) {
                tracing::debug!("telemetry refused: {e}");
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("subscribing to the telemetry")?;
    let sink = hub.clone();
    let alive = session
        .liveliness()
        .declare_subscriber(keys::pattern::alive(&run))
        .history(true)
        .callback(move |s| {
            if let Some(Key::Alive(role, id)) = keys::parse(&run, s.key_expr().as_str()) {
                sink.alive(role, id, s.kind() == bus::zenoh::sample::SampleKind::Put);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("watching the run's liveliness")?;
    Ok(vec![telemetry, alive])
}

/// Watches run `run` over zenoh and serves the page on `listen` until the
/// future is dropped (or the server fails); `ready` gets the address bound.
pub async fn watch(
    run: &str,
    zargs: &bus::ZenohArgs,
    listen: SocketAddr,
    ready: impl FnOnce(SocketAddr),
) -> anyhow::Result<()> {
    let zargs = zargs.member(run, bus::secure::Identity::Viewer);
    let session = bus::open(&zargs, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await?;
    let hub = Arc::new(Hub::new(run));
    let _subscribers = feed(&session, hub.clone()).await?;
    let (bound, serve) = bind(hub, listen).await?;
    ready(bound);
    serve.await
}

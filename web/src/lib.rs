//! `marionette web`: teach the robot from a browser. A local web server (axum on tokio, kept out of the
//! host library) serves a page of plain HTML, CSS and JavaScript built into the binary, and runs one live
//! teach session of `marionette-host` through it: the same [`Session`] as `marionette teach`, so the memory
//! file, its journal, the undo, the resume and the recording are the same whatever the front end.
//!
//! Map:
//! - [`serve`]: binds, prints the URL, runs the session's thread and the server until Ctrl-C or a failure.
//! - `stroke`: pointer events → the learner's data form (scale and resampling, and why).
//! - `worker`: the session's thread: streams each stroke to the device (early guesses), teaches it or
//!   recalls it, and asks the page every question of Figure 3.
//! - `server`: the routes, the page's files and the WebSocket; `guard`: the Host / Origin / token checks.
//! - `messages`: the JSON messages of the WebSocket; `outbox`: to every open page, and the present for a
//!   page opened later; `view`: the memory panel; `watch`: the camera's view of a performance and
//!   babbling's progress, as the device robot reports them.
//! - `page/`: `index.html`, `app.js`, `style.css` (no build step, nothing fetched at run time).

pub mod guard;
pub mod messages;
mod outbox;
mod server;
pub mod stroke;
pub mod view;
pub mod watch;
pub mod worker;

use std::net::{SocketAddr, TcpListener};
use std::sync::{mpsc, Arc, Mutex};

use marionette_host::learner::Memory;
use marionette_host::teach::{Recording, Robot, Session, SessionError, Source, TeachConfig};

pub use guard::Guard;
pub use outbox::Outbox;
pub use watch::PageWatch;
pub use worker::WorkerConfig;

/// The default address: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8700";

/// How long the server goes on after its session stopped, for the pages to get the reason.
const FAILURE_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// Why the server stopped.
#[derive(Debug, thiserror::Error)]
pub enum WebError {
    /// The address could not be listened on.
    #[error("listening on {addr}")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// No token could be made.
    #[error("making the URL's token: {0}")]
    Token(String),
    /// The server failed.
    #[error("the web server")]
    Serve(#[source] std::io::Error),
    /// The session failed (all it did is journaled: `--resume` goes on).
    #[error(transparent)]
    Session(#[from] SessionError),
}

/// What the server serves.
#[derive(Debug, Clone)]
pub struct WebConfig {
    /// Where to listen (port 0: any free port).
    pub listen: SocketAddr,
    /// The device's link, as the page names it.
    pub link: String,
    /// The session's thread.
    pub worker: WorkerConfig,
    /// Whether a camera watches the hand (`--camera`).
    pub camera: bool,
}

/// Listens on `cfg.listen`, calls `ready` with the page's URL (with its token beyond loopback: print it
/// once), and runs a live teach session of `robot` on `memory` through the page until Ctrl-C (`Ok`) or
/// until a step of the session fails. Everything goes to the pages through `outbox` (give the robot a
/// [`PageWatch`] of it to show its body).
#[allow(clippy::too_many_arguments)]
pub fn serve<R: Robot + Send + 'static>(
    cfg: &WebConfig,
    teach: TeachConfig,
    memory: Memory,
    robot: R,
    recording: Option<Recording>,
    outbox: Outbox,
    ready: impl FnOnce(&str),
) -> Result<(), WebError> {
    let listener = TcpListener::bind(cfg.listen).map_err(|source| WebError::Listen {
        addr: cfg.listen,
        source,
    })?;
    let addr = listener.local_addr().map_err(WebError::Serve)?;
    listener.set_nonblocking(true).map_err(WebError::Serve)?;
    let token = if Guard::needs_token(addr) {
        Some(guard::new_token().map_err(|e| WebError::Token(e.to_string()))?)
    } else {
        None
    };
    let url = match &token {
        Some(t) => format!("http://{addr}/?token={t}"),
        None => format!("http://{addr}/"),
    };
    outbox.send(messages::ToPage::Hello {
        area: stroke::AREA,
        step_ms: stroke::STEP_MS,
        report_every: cfg.worker.report_every,
        link: cfg.link.clone(),
        memory: teach.memory_path.display().to_string(),
        record: recording.as_ref().map(|r| r.path().display().to_string()),
        camera: cfg.camera,
    });
    let (inbox_tx, inbox) = mpsc::channel();
    let (done_tx, done) = tokio::sync::oneshot::channel::<()>();
    let worker_cfg = cfg.worker.clone();
    let worker_out = outbox.clone();
    let worker = std::thread::spawn(move || {
        let result = run_session(
            &teach,
            memory,
            robot,
            recording,
            &inbox,
            &worker_out,
            &worker_cfg,
        );
        let _ = done_tx.send(());
        result
    });
    let state = server::AppState {
        guard: Arc::new(Guard::new(addr, token)),
        inbox: Arc::new(Mutex::new(inbox_tx)),
        outbox,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(WebError::Serve)?;
    ready(&url);
    let stopped_by_session = runtime.block_on(async move {
        let listener = tokio::net::TcpListener::from_std(listener).map_err(WebError::Serve)?;
        // Not a graceful shutdown: open WebSockets would hold it forever.
        tokio::select! {
            r = axum::serve(listener, server::router(state)) => r.map_err(WebError::Serve).map(|()| false),
            _ = tokio::signal::ctrl_c() => Ok(false),
            _ = done => {
                // A failure was sent to the pages: let their sockets carry it before the server ends.
                tokio::time::sleep(FAILURE_GRACE).await;
                Ok(true)
            }
        }
    })?;
    // Open sockets are not waited for.
    runtime.shutdown_background();
    if stopped_by_session {
        return match worker.join() {
            Ok(r) => r.map_err(WebError::from),
            Err(p) => std::panic::resume_unwind(p),
        };
    }
    // Ctrl-C: the session's thread may be waiting for an answer that will not come; everything it did is
    // journaled, so the process ends with it.
    Ok(())
}

/// The session's thread: opens the session (which brings the device's tables in step with the memory) and
/// runs it through the pages. A failure of either is told to every page (and to one opened later) as
/// [`messages::ToPage::Failed`] before it is returned, so the person sees why the robot stopped.
pub fn run_session<R: Robot>(
    teach: &TeachConfig,
    memory: Memory,
    mut robot: R,
    recording: Option<Recording>,
    inbox: &mpsc::Receiver<messages::FromPage>,
    out: &Outbox,
    cfg: &WorkerConfig,
) -> Result<(), SessionError> {
    let result = Session::open(teach, Source::Live, memory, &mut robot, recording)
        .and_then(|mut session| worker::run(&mut session, inbox, out, cfg));
    if let Err(e) = &result {
        out.send(messages::ToPage::Failed {
            text: format!(
                "the session stopped: {}. Everything taught before is journaled: start the server again with --resume",
                with_causes(e)
            ),
        });
    }
    result
}

/// An error and its causes on one line (`a: b: c`), as the binary's log says them.
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use marionette_host::hmm::Sequence;
    use marionette_host::learner::{ConceptId, LearnerConfig, ModelId};
    use marionette_host::tables::TableBuildError;
    use marionette_host::teach::{RobotError, Start};

    /// A device that refuses the memory's tables.
    struct Refusing;

    impl Robot for Refusing {
        fn score(&mut self, _: &Sequence) -> Result<Vec<(ModelId, f64)>, RobotError> {
            Ok(Vec::new())
        }
        fn perform(&mut self, _: ConceptId) -> Result<bool, RobotError> {
            Ok(false)
        }
        fn sync(&mut self, _: &Memory) -> Result<(), RobotError> {
            Err(TableBuildError::TooManyPrototypes {
                prototypes: 70,
                max: 64,
            }
            .into())
        }
    }

    #[test]
    fn a_failed_session_is_told_to_the_pages_also_to_one_opened_later() {
        let dir = tempfile::tempdir().unwrap();
        let teach = TeachConfig {
            data_name: marionette_host::teach::LIVE.into(),
            memory_path: dir.path().join("m.json"),
            start: Start::Fresh,
            verbose: false,
        };
        let out = Outbox::new();
        let (open_page, _) = out.subscribe();
        let (_tx, inbox) = mpsc::channel();
        let cfg = WorkerConfig {
            subject: "t".into(),
            report_every: 4,
            started: 0,
        };
        let memory = Memory::new(LearnerConfig::default(), 1);
        let r = run_session(&teach, memory, Refusing, None, &inbox, &out, &cfg);
        assert!(r.is_err());
        let failed = |m: &messages::ToPage| match m {
            messages::ToPage::Failed { text } => text.contains("64 models but the memory has 70"),
            _ => false,
        };
        let mut open_page = open_page;
        assert!(failed(&open_page.try_recv().unwrap()), "the open page");
        let (_, present) = out.subscribe();
        assert!(
            present.iter().any(failed),
            "a page opened later: {present:?}"
        );
    }
}

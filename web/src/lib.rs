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
//!   page opened later; `view`: the memory panel.
//! - `page/`: `index.html`, `app.js`, `style.css` (no build step, nothing fetched at run time).

pub mod guard;
pub mod messages;
mod outbox;
mod server;
pub mod stroke;
pub mod view;
pub mod worker;

use std::net::{SocketAddr, TcpListener};
use std::sync::{mpsc, Arc, Mutex};

use marionette_host::learner::Memory;
use marionette_host::teach::{Recording, Robot, Session, SessionError, Source, TeachConfig};

pub use guard::Guard;
pub use outbox::Outbox;
pub use worker::WorkerConfig;

/// The default address: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8700";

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
}

/// Listens on `cfg.listen`, calls `ready` with the page's URL (with its token beyond loopback: print it
/// once), and runs a live teach session of `robot` on `memory` through the page until Ctrl-C (`Ok`) or
/// until a step of the session fails.
pub fn serve<R: Robot + Send + 'static>(
    cfg: &WebConfig,
    teach: TeachConfig,
    memory: Memory,
    robot: R,
    recording: Option<Recording>,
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
    let outbox = Outbox::new();
    outbox.send(messages::ToPage::Hello {
        area: stroke::AREA,
        step_ms: stroke::STEP_MS,
        report_every: cfg.worker.report_every,
        link: cfg.link.clone(),
        memory: teach.memory_path.display().to_string(),
        record: recording.as_ref().map(|r| r.path().display().to_string()),
    });
    let (inbox_tx, inbox) = mpsc::channel();
    let (done_tx, done) = tokio::sync::oneshot::channel::<()>();
    let worker_cfg = cfg.worker.clone();
    let worker_out = outbox.clone();
    let worker = std::thread::spawn(move || {
        let mut robot = robot;
        let result = Session::open(&teach, Source::Live, memory, &mut robot, recording)
            .and_then(|mut session| worker::run(&mut session, &inbox, &worker_out, &worker_cfg));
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
            _ = done => Ok(true),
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

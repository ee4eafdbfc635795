//! The HTTP side (axum on tokio): the page and its two files, built into the binary, and the WebSocket
//! that carries the session's messages both ways. Every request passes the [`Guard`] first.

use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use tokio::sync::broadcast::error::RecvError;

use crate::guard::Guard;
use crate::messages::{FromPage, ToPage};
use crate::outbox::Outbox;

const INDEX: &str = include_str!("../page/index.html");
const SCRIPT: &str = include_str!("../page/app.js");
const STYLE: &str = include_str!("../page/style.css");

/// Largest WebSocket message taken from a page (a few seconds of pointer events are a few KB).
const MAX_MESSAGE: usize = 1 << 20;

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    /// The checks.
    pub guard: Arc<Guard>,
    /// To the session's thread.
    pub inbox: Arc<Mutex<Sender<FromPage>>>,
    /// From it.
    pub outbox: Outbox,
}

/// The server's routes over `state`.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/app.js", get(script))
        .route("/style.css", get(style))
        .route("/ws", get(socket))
        .layer(middleware::from_fn_with_state(state.clone(), guard))
        .with_state(state)
}

async fn guard(State(s): State<AppState>, req: Request, next: Next) -> Response {
    let h = req.headers();
    let text = |name| {
        h.get(name)
            .and_then(|v: &header::HeaderValue| v.to_str().ok())
    };
    let path = req.uri().path();
    let needs_token = path == "/" || path == "/ws";
    match s.guard.check(
        text(header::HOST),
        text(header::ORIGIN),
        req.uri().query(),
        needs_token,
    ) {
        Ok(()) => next.run(req).await,
        Err(e) => (StatusCode::FORBIDDEN, e.to_string()).into_response(),
    }
}

fn file(kind: &'static str, body: &'static str) -> Response {
    let mut h = HeaderMap::new();
    h.insert(header::CONTENT_TYPE, kind.parse().expect("a content type"));
    h.insert(header::CACHE_CONTROL, "no-store".parse().expect("a header"));
    (h, body).into_response()
}

async fn index() -> Response {
    let mut r = file("text/html; charset=utf-8", INDEX);
    // Nothing but this server's own files and socket, and no framing by another page.
    r.headers_mut().insert(
        header::CONTENT_SECURITY_POLICY,
        "default-src 'self'; connect-src 'self'; img-src 'self' data:; frame-ancestors 'none'"
            .parse()
            .expect("a header"),
    );
    r
}

async fn script() -> Response {
    file("text/javascript; charset=utf-8", SCRIPT)
}

async fn style() -> Response {
    file("text/css; charset=utf-8", STYLE)
}

async fn socket(State(s): State<AppState>, up: WebSocketUpgrade) -> Response {
    up.max_message_size(MAX_MESSAGE)
        .on_upgrade(move |ws| talk(ws, s))
}

fn text(m: &ToPage) -> Message {
    Message::Text(serde_json::to_string(m).expect("messages serialise").into())
}

/// One page's socket: the present first, then every message of the session; what the page says goes to
/// the session's thread.
async fn talk(mut ws: WebSocket, s: AppState) {
    let (mut rx, present) = s.outbox.subscribe();
    for m in &present {
        if ws.send(text(m)).await.is_err() {
            return;
        }
    }
    loop {
        tokio::select! {
            m = rx.recv() => match m {
                Ok(m) => if ws.send(text(&m)).await.is_err() { return },
                Err(RecvError::Lagged(_)) => {
                    let (again, present) = s.outbox.subscribe();
                    rx = again;
                    for m in &present {
                        if ws.send(text(m)).await.is_err() { return }
                    }
                }
                Err(RecvError::Closed) => return,
            },
            m = ws.recv() => match m {
                Some(Ok(Message::Text(t))) => match serde_json::from_str::<FromPage>(&t) {
                    Ok(m) => {
                        let sent = s.inbox.lock().map(|i| i.send(m).is_ok()).unwrap_or(false);
                        if !sent { return }
                    }
                    Err(e) => {
                        let n = ToPage::Notice { text: format!("the server did not understand the page: {e}") };
                        if ws.send(text(&n)).await.is_err() { return }
                    }
                },
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => {}
            },
        }
    }
}

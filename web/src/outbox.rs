//! What the session says to every open page: each message goes to all of them, and the last of each
//! kind that describes the present (the hello, the memory, the phase, an open question) is kept so that a
//! page opened or reloaded later starts where the session is.

use std::sync::{Arc, Mutex};

use tokio::sync::broadcast;

use crate::messages::ToPage;

/// The session's side of the pages' messages. Cheap to clone.
#[derive(Clone)]
pub struct Outbox {
    sender: broadcast::Sender<ToPage>,
    present: Arc<Mutex<Present>>,
}

#[derive(Default)]
struct Present {
    hello: Option<ToPage>,
    memory: Option<ToPage>,
    state: Option<ToPage>,
    question: Option<ToPage>,
    failed: Option<ToPage>,
}

impl Default for Outbox {
    fn default() -> Self {
        Self::new()
    }
}

impl Outbox {
    /// An outbox with no page yet.
    pub fn new() -> Self {
        // Early guesses come some 15 a second; a page that falls this far behind gets the present again.
        let (sender, _) = broadcast::channel(1024);
        Outbox {
            sender,
            present: Arc::default(),
        }
    }

    /// Sends `m` to every open page.
    pub fn send(&self, m: ToPage) {
        {
            let mut p = self.present.lock().unwrap_or_else(|e| e.into_inner());
            match &m {
                ToPage::Hello { .. } => p.hello = Some(m.clone()),
                ToPage::Memory(_) => p.memory = Some(m.clone()),
                ToPage::State { .. } => {
                    // A new phase answers the open question.
                    p.question = None;
                    p.state = Some(m.clone());
                }
                ToPage::Guess { .. } | ToPage::AskNew { .. } | ToPage::AskName { .. } => {
                    p.question = Some(m.clone())
                }
                ToPage::Failed { .. } => p.failed = Some(m.clone()),
                _ => {}
            }
        }
        // No page open: nothing to tell.
        let _ = self.sender.send(m);
    }

    /// A page's subscription, and the messages that bring it to the present (send them first).
    pub fn subscribe(&self) -> (broadcast::Receiver<ToPage>, Vec<ToPage>) {
        let p = self.present.lock().unwrap_or_else(|e| e.into_inner());
        // Subscribed under the lock: nothing sent in between is missed or doubled.
        let rx = self.sender.subscribe();
        let present = [&p.hello, &p.memory, &p.state, &p.question, &p.failed]
            .into_iter()
            .flatten()
            .cloned()
            .collect();
        (rx, present)
    }
}

//! Who may talk to the server. The page can move the robot, so a page served from anywhere else must not
//! be able to reach it through the person's browser: every request must name the served address as its
//! `Host` (a DNS-rebinding page names its own) and, when it carries an `Origin` (browsers send one with
//! every WebSocket handshake and cross-site request), that origin must be the served one. On an address
//! other than loopback a token is needed as well, printed once in the URL: the page and its WebSocket
//! carry it as `?token=`.

use std::net::SocketAddr;

/// Why a request was refused (the reply's text).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    /// No `Host`, or another than the served address.
    #[error("refused: Host {0:?} is not the address this server serves")]
    Host(String),
    /// An `Origin` other than the served one.
    #[error("refused: Origin {0:?} is not this server's page")]
    Origin(String),
    /// No token or a wrong one.
    #[error("refused: this server listens beyond loopback and needs the token printed in its URL")]
    Token,
}

/// The checks of one server.
#[derive(Debug, Clone)]
pub struct Guard {
    /// `Host` values that name the served address (`ip:port`, and `localhost:port` on loopback).
    hosts: Vec<String>,
    /// Listening on every address (0.0.0.0, [::]): any `Host`, but the token is always needed.
    any_host: bool,
    token: Option<String>,
}

/// A new random token (128 bits, hex).
pub fn new_token() -> Result<String, getrandom::Error> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

impl Guard {
    /// The checks for a server bound to `addr`: a token is needed (and must be given) unless `addr` is
    /// loopback.
    pub fn new(addr: SocketAddr, token: Option<String>) -> Self {
        let port = addr.port();
        let mut hosts = vec![addr.to_string()];
        if addr.ip().is_loopback() {
            hosts.push(format!("localhost:{port}"));
        }
        Guard {
            hosts,
            any_host: addr.ip().is_unspecified(),
            token,
        }
    }

    /// Whether this server needs a token.
    pub fn needs_token(addr: SocketAddr) -> bool {
        !addr.ip().is_loopback()
    }

    /// The token, when there is one.
    pub fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    /// Checks a request's `Host`, `Origin` and, for the page and its WebSocket (`needs_token`), the token
    /// in its query string.
    pub fn check(
        &self,
        host: Option<&str>,
        origin: Option<&str>,
        query: Option<&str>,
        needs_token: bool,
    ) -> Result<(), Refused> {
        let host = host.unwrap_or("");
        let host_ok = (self.any_host && !host.is_empty())
            || self.hosts.iter().any(|h| h.eq_ignore_ascii_case(host));
        if !host_ok {
            return Err(Refused::Host(host.to_string()));
        }
        if let Some(o) = origin {
            if !o.eq_ignore_ascii_case(&format!("http://{host}")) {
                return Err(Refused::Origin(o.to_string()));
            }
        }
        if let (Some(want), true) = (&self.token, needs_token) {
            let given = query
                .unwrap_or("")
                .split('&')
                .find_map(|kv| kv.strip_prefix("token="))
                .unwrap_or("");
            if !same_bytes(given.as_bytes(), want.as_bytes()) {
                return Err(Refused::Token);
            }
        }
        Ok(())
    }
}

/// Compares in time independent of where the bytes differ (a token must not leak a byte at a time).
fn same_bytes(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loopback() -> Guard {
        Guard::new("127.0.0.1:8700".parse().unwrap(), None)
    }

    #[test]
    fn the_served_page_passes_on_loopback() {
        let g = loopback();
        for host in ["127.0.0.1:8700", "localhost:8700"] {
            let origin = format!("http://{host}");
            assert_eq!(g.check(Some(host), Some(&origin), None, true), Ok(()));
            assert_eq!(
                g.check(Some(host), None, None, true),
                Ok(()),
                "no Origin: not a cross-site request"
            );
        }
    }

    #[test]
    fn a_foreign_origin_or_host_is_refused() {
        let g = loopback();
        let e = g.check(
            Some("127.0.0.1:8700"),
            Some("http://evil.example"),
            None,
            true,
        );
        assert_eq!(e, Err(Refused::Origin("http://evil.example".into())));
        // A page on another port of the same machine is another origin.
        let e = g.check(
            Some("127.0.0.1:8700"),
            Some("http://127.0.0.1:9000"),
            None,
            false,
        );
        assert!(matches!(e, Err(Refused::Origin(_))));
        // DNS rebinding: the browser sends the attacker's name as Host.
        let e = g.check(
            Some("evil.example:8700"),
            Some("http://evil.example:8700"),
            None,
            true,
        );
        assert_eq!(e, Err(Refused::Host("evil.example:8700".into())));
        assert!(matches!(
            g.check(None, None, None, false),
            Err(Refused::Host(_))
        ));
    }

    #[test]
    fn beyond_loopback_the_token_is_needed_where_asked() {
        let addr: SocketAddr = "192.0.2.7:8700".parse().unwrap();
        assert!(Guard::needs_token(addr));
        assert!(!Guard::needs_token("[::1]:8700".parse().unwrap()));
        let g = Guard::new(addr, Some("abc123".into()));
        let host = Some("192.0.2.7:8700");
        assert_eq!(g.check(host, None, Some("token=abc123"), true), Ok(()));
        assert_eq!(g.check(host, None, Some("x=1&token=abc123"), true), Ok(()));
        assert_eq!(
            g.check(host, None, Some("token=abc124"), true),
            Err(Refused::Token)
        );
        assert_eq!(g.check(host, None, None, true), Err(Refused::Token));
        assert_eq!(
            g.check(host, None, None, false),
            Ok(()),
            "the page's scripts hold nothing"
        );
        let any = Guard::new("0.0.0.0:8700".parse().unwrap(), Some("t".into()));
        assert_eq!(
            any.check(Some("10.1.2.3:8700"), None, Some("token=t"), true),
            Ok(())
        );
        assert_eq!(
            any.check(Some("10.1.2.3:8700"), None, None, true),
            Err(Refused::Token)
        );
    }

    #[test]
    fn tokens_are_random() {
        let (a, b) = (new_token().unwrap(), new_token().unwrap());
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
    }
}

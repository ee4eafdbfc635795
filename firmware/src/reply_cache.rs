//! The reply cache: the last request's identity and its reply, so that a retry is answered again
//! instead of being run twice.

use marionette_protocol::MAX_PACKET;

/// The last request's identity (tag and CRC) and its reply, so that a host's retry of a request whose
/// reply was lost gets the same reply again instead of running the command twice.
pub(crate) struct ReplyCache {
    pub(crate) key: Option<(u8, u32)>,
    /// `None`: the request had no reply (a streamed frame).
    len: Option<usize>,
    buf: [u8; MAX_PACKET],
}

impl ReplyCache {
    pub(crate) const fn new() -> Self {
        Self {
            key: None,
            len: None,
            buf: [0; MAX_PACKET],
        }
    }

    /// On a retry of the cached request, copies its reply into `out`: `Some(reply length, if any)`.
    pub(crate) fn hit(&self, key: (u8, u32), out: &mut [u8]) -> Option<Option<usize>> {
        if self.key != Some(key) {
            return None;
        }
        Some(self.len.and_then(|len| {
            out.get_mut(..len)?.copy_from_slice(&self.buf[..len]);
            Some(len)
        }))
    }

    pub(crate) fn store(&mut self, key: (u8, u32), len: Option<usize>, out: &[u8]) {
        self.key = Some(key);
        self.len = len.filter(|&l| l <= MAX_PACKET && l <= out.len());
        if let Some(l) = self.len {
            self.buf[..l].copy_from_slice(&out[..l]);
        }
    }
}

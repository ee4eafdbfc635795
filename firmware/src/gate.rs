//! Who may do what: the device's key, its counter mark, the provisioning state, and which requests need a
//! signature (protocol README section 10).
//!
//! * Open to anyone: `Hello`, `TableStatus`, `TableVerify`, `DeviceInfo`, and `Stop`, which is carried out even when its
//!   signature is wrong or replayed.
//! * Changes (`TableBegin`, `TableChunk`, `TableActivate`, `TableActivateRollback`, `Play`, `PlayOnce`) need a valid
//!   signature, except in the provisioning state; a device without a key refuses them (`NoKey`) until it is
//!   provisioned.
//! * Scoring (`DemoBegin`, `Frame`, `DemoEnd`) is open, except that a demonstration begun by a signed
//!   request is the signed host's: unsigned requests cannot reset, feed or end it.
//! * `SetKey` is taken only in the provisioning state, which it ends.
//!
//! Outside the provisioning state only signed requests feed the player's watchdog (a stranger's `Hello`
//! cannot hold a program in motion), and a retry answered from the reply cache never does (it may be a
//! stranger repeating the host's packet).

use marionette_protocol::auth::{Authenticator, Key};
use marionette_protocol::signed::Signature;
use marionette_protocol::{AuthError, Request, WireError};

/// What a request needs before it is carried out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Anyone may send it.
    Nothing,
    /// It changes the device: signed (unsigned only in the provisioning state).
    Signature,
    /// It touches a demonstration: signed when the running demonstration is the signed host's.
    DemoOwner,
    /// It provisions: only in the provisioning state.
    Provisioning,
}

/// What `request` needs.
pub fn need(request: &Request) -> Need {
    match request {
        Request::Hello(_)
        | Request::TableStatus(_)
        | Request::TableVerify(_)
        | Request::DeviceInfo
        | Request::Stop => Need::Nothing,
        Request::TableBegin(_)
        | Request::TableChunk(_)
        | Request::TableActivate(_)
        | Request::TableActivateRollback(_) => Need::Signature,
        Request::Play(_) | Request::PlayOnce(_) => Need::Signature,
        Request::DemoBegin(_) | Request::Frame(_) | Request::DemoEnd => Need::DemoOwner,
        Request::SetKey(_) => Need::Provisioning,
    }
}

/// Who sent a request, as far as the device can tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sender {
    /// Unsigned: anyone.
    Anyone,
    /// Signed with the device's key, counter fresh.
    Owner,
}

/// The device's authentication state (the key itself is kept in flash by [`crate::keystore`]).
#[derive(Clone)]
pub struct Gate {
    auth: Option<Authenticator>,
    provisioning: bool,
    mark: u64,
}

/// What checking a signature found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// Authentic and fresh: the counter may be accepted.
    Fresh,
    /// Authentic, counter not above the mark.
    Replayed {
        /// The device's mark.
        mark: u64,
    },
    /// Not authentic (or no key to check it with).
    Refused(AuthError),
}

impl Gate {
    /// The state at boot: the stored key and lease end (every counter up to it may have been used
    /// before the reboot, so it is the mark).
    pub fn new(key: Option<&Key>, lease_end: u64) -> Self {
        Self {
            auth: key.map(Authenticator::new),
            provisioning: false,
            mark: lease_end,
        }
    }

    /// The authenticator of the device's key, if provisioned.
    pub fn authenticator(&self) -> Option<&Authenticator> {
        self.auth.as_ref()
    }

    /// True when the device has a key.
    pub fn has_key(&self) -> bool {
        self.auth.is_some()
    }

    /// True while in the provisioning state.
    pub fn provisioning(&self) -> bool {
        self.provisioning
    }

    /// Enters or leaves the provisioning state (a board enters it when its provisioning input was held at
    /// boot).
    pub fn set_provisioning(&mut self, on: bool) {
        self.provisioning = on;
    }

    /// The largest counter accepted (or the lease end at boot).
    pub fn mark(&self) -> u64 {
        self.mark
    }

    /// True when unsigned changes are taken: only in the provisioning state, which a person causes with
    /// the board in hand. A device without a key outside it takes no change at all, so that nobody on the
    /// line can use it before its owner has provisioned it.
    pub fn open(&self) -> bool {
        self.provisioning
    }

    /// Checks a signature against the key and the mark (does not accept the counter).
    pub fn check(&self, signature: &Signature<'_>) -> Check {
        let Some(auth) = &self.auth else {
            return Check::Refused(AuthError::NoKey);
        };
        if !signature.verify(auth) {
            return Check::Refused(AuthError::BadTag);
        }
        if signature.counter <= self.mark {
            return Check::Replayed { mark: self.mark };
        }
        Check::Fresh
    }

    /// Accepts a fresh counter: from now on nothing up to it is.
    pub fn accept(&mut self, counter: u64) {
        self.mark = self.mark.max(counter);
    }

    /// Installs a newly provisioned key and leaves the provisioning state.
    pub fn provisioned(&mut self, key: &Key) {
        self.auth = Some(Authenticator::new(key));
        self.provisioning = false;
    }

    /// May `sender` have `request` carried out, given whether the running demonstration (if any) is the
    /// signed host's?
    pub fn permit(
        &self,
        request: &Request,
        sender: Sender,
        owned_demo: bool,
    ) -> Result<(), WireError> {
        let refuse = |why| Err(WireError::Unauthenticated(why));
        match (need(request), sender) {
            (Need::Provisioning, _) if !self.provisioning => refuse(AuthError::NotProvisioning),
            (Need::Signature, Sender::Anyone) if !self.open() => refuse(if self.has_key() {
                AuthError::Missing
            } else {
                AuthError::NoKey
            }),
            (Need::DemoOwner, Sender::Anyone) if owned_demo => refuse(AuthError::Missing),
            _ => Ok(()),
        }
    }

    /// True when a request from `sender` counts as the host being there, for the player's watchdog.
    pub fn feeds_watchdog(&self, sender: Sender) -> bool {
        sender == Sender::Owner || self.open()
    }
}

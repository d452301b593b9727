//! What a station exchanges with those who watch it, apart from its peer: its status out
//! (where any monitoring client reads it) and operator commands in (e-stop, acknowledge and
//! start from a status service). A channel of its own, as the peer's frames have
//! [`crate::link::Link`]: impairing the peer link leaves it alone, and a transport without
//! monitoring ([`Unwatched`]) has none.

use crate::link::{Frame, LinkError};
use crate::status::StationStatus;

/// A station's status and command channel.
pub trait Supervision {
    /// Publishes this station's status where monitoring clients read it.
    ///
    /// # Errors
    /// [`LinkError`] when publishing failed.
    fn publish_status(&mut self, status: &StationStatus) -> Result<(), LinkError>;

    /// The next operator command frame addressed to this station, kept apart from the peer's
    /// control frames so that only `Control` messages are taken from it.
    ///
    /// # Errors
    /// The transport failed.
    fn try_recv_command(&mut self) -> Result<Option<Frame>, LinkError>;
}

/// No one watches (in-memory and point-to-point trials): status goes nowhere and no command
/// arrives.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unwatched;

impl Supervision for Unwatched {
    fn publish_status(&mut self, _status: &StationStatus) -> Result<(), LinkError> {
        Ok(())
    }

    fn try_recv_command(&mut self) -> Result<Option<Frame>, LinkError> {
        Ok(None)
    }
}

//! The stages a delay compensation method takes in a station's period, and what each sees.
//! Every stage defaults to the uncompensated law.

use control_core::SamplePeriod;
use control_core::bilateral::{ModalBilateral, Role, SideState};
use control_core::pipeline::HoldGains;
use protocol::{MethodPayload, Sample};

use crate::supervisor::{SafetyLimits, SafetyState};

/// What a method is built with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildContext {
    /// The station's role.
    pub role: Role,
    /// The control period.
    pub period: SamplePeriod,
}

/// The `remote` stage's view: this period's local state, before the law.
#[derive(Debug, Clone, Copy)]
pub struct RemoteStage<'a> {
    /// This station's state as sensed.
    pub local: &'a SideState<1>,
    /// The supervisor's state before this period's update.
    pub state: SafetyState,
    /// The hold behaviour's gains (the servo gains of Table 4.3).
    pub hold: &'a HoldGains,
}

/// What the `compensate` stage gives the law in place of the received remote state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compensated {
    /// The remote state the law uses.
    pub remote: SideState<1>,
    /// The method's round trip in periods, where it measures one.
    pub round_trip_ticks: Option<u32>,
}

/// The `law` stage's view.
#[derive(Debug, Clone, Copy)]
pub struct LawStage<'a> {
    /// This station's role.
    pub role: Role,
    /// This station's state as sensed.
    pub local: &'a SideState<1>,
    /// The newest remote sample, as received.
    pub remote: Option<&'a Sample>,
    /// Its state as the station takes it: at a master the slave's force clamped to the force
    /// limit (a slave past it faults itself, so a larger one is not a force to render).
    pub received: Option<&'a SideState<1>>,
    /// The alignment ramp, 0 → 1 while aligning.
    pub ramp: f64,
    /// The 4-channel law (its gains and scaling).
    pub law: &'a ModalBilateral<1>,
    /// The hold behaviour's gains.
    pub hold: &'a HoldGains,
    /// This station's nominal inertia (kg), whose acceleration the law commands.
    pub inertia_kg: f64,
    /// The period the law acts over (s): the measured one, or the nominal one when it cannot
    /// be measured. The channel's energy this period is the method's
    /// [power](DelayCompensation::channel_power_w) times it.
    pub period_s: f64,
    /// The network two-port's observer `W` at this end before this period (J,
    /// [`control_core::network_port`]).
    pub channel_observer_j: f64,
}

/// The `channel_power_w` stage's view: this period's state on both sides of the channel.
#[derive(Debug, Clone, Copy)]
pub struct ChannelStage<'a> {
    /// This station's state as sensed.
    pub local: &'a SideState<1>,
    /// The newest remote state as the station takes it (a master's clamped force).
    pub received: Option<&'a SideState<1>>,
}

/// The law a method asks for this period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LawChoice {
    /// The 4-channel law (Eq. 3.10); with `slave_reference`, also the slave's acceleration
    /// reference, handed to [`DelayCompensation::outgoing`].
    FourChannel {
        /// Compute the slave's reference too (a `cdob` master sends it).
        slave_reference: bool,
    },
    /// This acceleration reference (m/s²) in place of the law.
    Replaced(f64),
}

/// The wire fields a method fills in this period's sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outgoing {
    /// The method's own wire field (a `cdob` master's reference, a wave, an `mmt` slave's
    /// environment model).
    pub method: Option<MethodPayload>,
    /// The force to send in place of the force estimate, where the method's channel carries
    /// another force (`tdpa`'s slave: its coupling's).
    pub force_n: Option<f64>,
}

/// One delay compensation method at one station. Every stage defaults to the uncompensated
/// law; no stage may allocate, lock or block (it runs in the control period).
pub trait DelayCompensation {
    /// A sample arrived (called for every arrival, before it may become the newest).
    fn receive(&mut self, sample: &Sample) {
        let _ = sample;
    }
    /// The period's first stage after sensing.
    fn remote(&mut self, stage: &RemoteStage<'_>) {
        let _ = stage;
    }
    /// The remote state for the law, or `None` for the state as received.
    fn compensate(&mut self, received: &SideState<1>, remote: &Sample) -> Option<Compensated> {
        let _ = (received, remote);
        None
    }
    /// The law this period.
    fn law(&mut self, stage: &LawStage<'_>) -> LawChoice {
        let _ = stage;
        LawChoice::FourChannel {
            slave_reference: false,
        }
    }
    /// A position the received data makes this station servo to, checked against the stroke
    /// with the received positions (the receiver's envelope).
    fn envelope_position_m(&self) -> Option<f64> {
        None
    }
    /// Whether the method's own field in the newest remote sample is inside its envelope
    /// (a `cdob` reference's model velocity, an `mmt` model); one outside faults the station as
    /// a remote position outside the stroke does.
    fn remote_in_envelope(&self, remote: &Sample, limits: &SafetyLimits) -> bool {
        let _ = (remote, limits);
        true
    }
    /// The station enters `Aligning`: the channel restarts where the devices are.
    fn on_alignment(&mut self) {}
    /// A new session with a (possibly restarted) peer.
    fn begin_session(&mut self) {}
    /// Whether the method numbers the outgoing samples (through `seq`) instead of the core's
    /// counter.
    fn owns_sequence(&self) -> bool {
        false
    }
    /// The wire fields of this period's sample, with the slave's reference if the law computed
    /// one; a method that [owns the sequence](DelayCompensation::owns_sequence) sets `seq`.
    fn outgoing(&mut self, slave_reference_m_s2: Option<f64>, seq: &mut u32) -> Outgoing {
        let _ = (slave_reference_m_s2, seq);
        Outgoing::default()
    }
    /// The sequence number to echo in place of the newest received one.
    fn echo_seq(&self) -> Option<u32> {
        None
    }
    /// The period is over; `law_applied` if the law (not a hold) drove the device.
    fn period_end(&mut self, law_applied: bool) {
        let _ = law_applied;
    }
    /// The power (W) entering the network two-port at this end this period, with the method's
    /// power variables ([`control_core::network_port`]); called after [`DelayCompensation::law`]
    /// in a period whose law drives the device. The default is the 4-channel channel's.
    fn channel_power_w(&self, stage: &ChannelStage<'_>) -> f64 {
        four_channel_power_w(stage)
    }
}

/// The power entering a 4-channel channel at one end (W): the master's velocity goes forward
/// against the slave's force coming back, and the master's force forward against the slave's
/// velocity (Rebelo & Schiele 2015's two power flows of a 4-channel architecture). With `v`,
/// `f` this end's velocity and external force and `v_r`, `f_r` the peer's as received,
///
/// ```text
///   P = f · v_r − f_r · v        (the same expression at both ends)
/// ```
///
/// at the master `−f_s v_m` (pushing into an object, `f_s < 0`: energy in) plus `f_m v_s`; at
/// the slave the same with the roles swapped. With no delay the two ends' powers cancel:
/// the channel neither stores nor generates energy; delay makes it do both. Positions are not
/// power variables: the law's position channel acts through the velocities it produces.
#[must_use]
pub fn four_channel_power_w(stage: &ChannelStage<'_>) -> f64 {
    let Some(r) = stage.received else { return 0.0 };
    let (v, f) = (stage.local.velocity_m_s[0], stage.local.force_n[0]);
    f * r.velocity_m_s[0] - r.force_n[0] * v
}

/// The first axis of a wire vector (0 when empty).
pub fn first(a: &protocol::Axes) -> f64 {
    a.as_slice().first().copied().unwrap_or(0.0)
}

/// A one-axis wire vector.
pub fn axes1(v: f64) -> protocol::Axes {
    let mut a = protocol::Axes::zeros(1);
    a.as_mut_slice()[0] = v;
    a
}

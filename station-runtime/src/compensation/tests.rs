//! The registration and a method added by one module and one line.

use std::collections::VecDeque;

use control_core::pipeline::Instrument;
use plant::rig::{RigConfig, RigEnvironment};
use plant::simulated_device::simulated_devices;

use control_core::SamplePeriod;
use control_core::bilateral::Role;

use crate::compensation::stage::{BuildContext, DelayCompensation};
use crate::compensation::{Compensation, MethodState, cdob, mmt, none, passthrough};
use crate::core::{PassivityConfig, PeriodOutput, station_pair};
use crate::supervisor::SafetyLimits;
use crate::supervisor::SafetyState;

/// Both cores of `compensation` over a 20-period (2 ms) delay each way for 2 s; every
/// period's outputs.
fn run(compensation: Compensation) -> Vec<(PeriodOutput, PeriodOutput)> {
    run_pair(compensation, RigEnvironment::Soft, 20_000, |_| {})
}

/// Both cores of `compensation` on the forceps against `environment` for `periods`, over a
/// 20-period (2 ms) delay each way, the slave's samples to the master passed through
/// `tamper`; every period's outputs.
fn run_pair(
    compensation: Compensation,
    environment: RigEnvironment,
    periods: u32,
    mut tamper: impl FnMut(&mut protocol::Sample),
) -> Vec<(PeriodOutput, PeriodOutput)> {
    let rig = RigConfig::thesis(Instrument::Forceps, environment);
    let (pipeline, m, s) = simulated_devices(&rig).unwrap();
    let (mut master, mut slave) = station_pair(
        pipeline,
        m,
        s,
        compensation,
        PassivityConfig::default(),
        SafetyLimits::default(),
    )
    .unwrap();
    master.supervisor().start();
    slave.supervisor().start();
    let (mut to_slave, mut to_master) = (VecDeque::new(), VecDeque::new());
    let mut out = Vec::new();
    for k in 0..periods {
        let now_s = f64::from(k) * 1e-4;
        let at_master = (to_master.len() >= 20)
            .then(|| to_master.pop_front())
            .flatten();
        let at_slave = (to_slave.len() >= 20)
            .then(|| to_slave.pop_front())
            .flatten();
        let om = master.step(now_s, at_master.as_ref(), false);
        let os = slave.step(now_s, at_slave.as_ref(), false);
        let mut back = os.sample;
        tamper(&mut back);
        to_slave.push_back(om.sample);
        to_master.push_back(back);
        out.push((om, os));
    }
    out
}

#[test]
fn a_method_registered_by_one_line_takes_its_stages_and_a_pass_through_changes_nothing() {
    // The registration gives the method its configuration, name and dispatch.
    let parsed: Compensation = toml::from_str("method = \"passthrough\"").unwrap();
    assert_eq!(parsed, Compensation::Passthrough(passthrough::Params {}));
    assert_eq!(parsed.name(), "passthrough");
    assert_eq!(Compensation::from_name("passthrough"), Ok(parsed));
    let e = Compensation::from_name("smith").unwrap_err();
    assert!(
        e.contains("none | cdob | tdpa | wave | mmt | passthrough"),
        "{e}"
    );
    let e = toml::from_str::<Compensation>("method = \"passthrough\"\ngain = 1.0").unwrap_err();
    assert!(e.to_string().contains("gain"), "{e}");
    // Its stages run, and reproduce the uncompensated law bit for bit.
    let none = run(Compensation::None(none::Params {}));
    let through = run(parsed);
    assert_eq!(none.len(), through.len());
    let engaged = none
        .iter()
        .filter(|(m, _)| m.state == SafetyState::Engaged)
        .count();
    assert!(engaged > 15_000, "the pair engaged for {engaged} periods");
    for (k, (a, b)) in none.iter().zip(&through).enumerate() {
        assert_eq!(a, b, "period {k}");
    }
    let mut state = parsed
        .build(&BuildContext {
            role: Role::Master,
            period: SamplePeriod::THESIS,
        })
        .unwrap();
    state.receive(&none[0].1.sample);
    assert!(matches!(state, MethodState::Passthrough(p) if p.received == 1));
}

#[test]
fn every_registered_method_parses_by_name_and_keeps_its_toml_form() {
    for name in ["none", "cdob", "tdpa", "wave", "mmt"] {
        let c = Compensation::from_name(name).unwrap();
        assert_eq!(c.name(), name);
        let text = toml::to_string(&c).unwrap();
        assert!(text.starts_with(&format!("method = \"{name}\"")), "{text}");
        assert_eq!(toml::from_str::<Compensation>(&text).unwrap(), c);
    }
    let cdob: Compensation = toml::from_str("method = \"cdob\"\ncutoff_rad_s = 500.0").unwrap();
    assert_eq!(
        cdob,
        Compensation::Cdob(cdob::Params {
            cutoff_rad_s: 500.0,
            rebase_rad_s: 10.0
        })
    );
}

/// Both `mmt` cores on the hard object for 1 s, the slave's samples passed through `tamper`:
/// the master's outputs.
fn mmt_master_behind(tamper: impl FnMut(&mut protocol::Sample)) -> Vec<PeriodOutput> {
    run_pair(
        Compensation::Mmt(mmt::Params::default()),
        RigEnvironment::Hard,
        10_000,
        tamper,
    )
    .into_iter()
    .map(|(m, _)| m)
    .collect()
}

#[test]
fn an_mmt_slave_sends_a_model_and_a_model_outside_the_envelope_faults_the_master() {
    use protocol::{EnvironmentModel, MethodPayload};
    // As sent: every slave sample carries a model, and the pair engages and stays engaged.
    let mut models = 0;
    let honest = mmt_master_behind(|s| models += usize::from(s.environment().is_some()));
    assert_eq!(models, honest.len());
    assert_eq!(honest.last().unwrap().state, SafetyState::Engaged);
    // A hostile slave with a valid certificate: each of these models faults the master.
    let one = |v: f64| protocol::Axes::new(&[v]).unwrap();
    for (k, d, c) in [
        (1e9, 0.0, 0.0),    // stiffer than the envelope
        (-500.0, 0.0, 0.0), // active
        (0.0, -5.0, 0.0),   // active damping
        (0.0, 1e6, 0.0),    // more damping than the envelope
        (0.0, 0.0, 500.0),  // 500 N where the slave is
    ] {
        let out = mmt_master_behind(|s| {
            s.method = Some(MethodPayload::Environment(EnvironmentModel {
                stiffness_n_per_m: one(k),
                damping_n_s_per_m: one(d),
                force_at_origin_n: one(c),
            }));
        });
        let last = out.last().unwrap();
        assert_eq!(last.state, SafetyState::Faulted, "K {k}, D {d}, c {c}");
        assert!(
            out.iter().all(|o| o.state != SafetyState::Engaged),
            "K {k}, D {d}, c {c}: engaged on a hostile model"
        );
    }
}

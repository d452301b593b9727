//! The registration and a method added by one module and one line.

use std::collections::VecDeque;

use control_core::pipeline::Instrument;
use plant::rig::{RigConfig, RigEnvironment};
use plant::simulated_device::simulated_devices;

use control_core::SamplePeriod;
use control_core::bilateral::Role;

use crate::compensation::stage::{BuildContext, DelayCompensation};
use crate::compensation::{Compensation, MethodState, cdob, none, passthrough};
use crate::core::{PassivityConfig, PeriodOutput, station_pair};
use crate::supervisor::SafetyLimits;
use crate::supervisor::SafetyState;

/// Both cores of `compensation` over a 20-period (2 ms) delay each way for 2 s; every
/// period's outputs.
fn run(compensation: Compensation) -> Vec<(PeriodOutput, PeriodOutput)> {
    let rig = RigConfig::thesis(Instrument::Forceps, RigEnvironment::Soft);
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
    for k in 0..20_000_u32 {
        let now_s = f64::from(k) * 1e-4;
        let at_master = (to_master.len() >= 20)
            .then(|| to_master.pop_front())
            .flatten();
        let at_slave = (to_slave.len() >= 20)
            .then(|| to_slave.pop_front())
            .flatten();
        let om = master.step(now_s, at_master.as_ref(), false);
        let os = slave.step(now_s, at_slave.as_ref(), false);
        to_slave.push_back(om.sample);
        to_master.push_back(os.sample);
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
    let e = Compensation::from_name("mmt").unwrap_err();
    assert!(e.contains("none | cdob | tdpa | wave | passthrough"), "{e}");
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
    for name in ["none", "cdob", "tdpa", "wave"] {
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

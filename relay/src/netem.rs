//! The same profile for `tc netem`, on kernels that have it (`deploy/netem/` uses the relay
//! where they do not). netem covers a subset: what it cannot express is refused by name, not
//! approximated, so a trial never runs under a different impairment than its metadata says.

use protocol::impair::{DelayVariation, ImpairmentProfile, Jitter, Loss};

/// A profile feature netem cannot express.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("netem cannot express `{field}`: {reason}; use telehaptic-relay for this profile")]
pub struct Unsupported {
    /// The profile's field.
    pub field: &'static str,
    /// Why.
    pub reason: &'static str,
}

fn pct(p: f64) -> String {
    format!("{}%", p * 100.0)
}

/// The arguments after `tc qdisc add dev DEV root netem` for one direction.
///
/// # Errors
/// [`Unsupported`] naming the first field netem has no equivalent for.
pub fn netem_args(p: &ImpairmentProfile) -> Result<Vec<String>, Unsupported> {
    let refuse = |field, reason| Err(Unsupported { field, reason });
    if p.variation != DelayVariation::Constant {
        return refuse("variation", "netem's delay is constant over time");
    }
    if !p.outages.is_empty() {
        return refuse("outages", "netem has no scheduled outages");
    }
    if !p.trace_ms.is_empty() {
        return refuse("trace_ms", "netem replays no delay traces");
    }
    if p.reorder_probability > 0.0 {
        return refuse(
            "reorder_probability",
            "netem reorders by sending some packets early, not late",
        );
    }
    let ms = |v: f64| format!("{v}ms");
    let mut args = vec!["delay".to_owned(), ms(p.delay_ms)];
    match p.jitter {
        Jitter::None => {}
        Jitter::Uniform { half_width_ms } => args.push(ms(half_width_ms)),
        Jitter::Normal { std_ms } => {
            args.extend([ms(std_ms), "distribution".into(), "normal".into()]);
        }
        Jitter::Pareto { .. } => {
            return refuse("jitter", "netem's pareto table is not this shifted Pareto");
        }
    }
    match p.loss {
        Loss::None => {}
        Loss::Bernoulli { probability } => {
            args.extend(["loss".into(), "random".into(), pct(probability)]);
        }
        Loss::GilbertElliott {
            p_good_to_bad,
            p_bad_to_good,
            loss_in_good,
            loss_in_bad,
        } => args.extend([
            "loss".into(),
            "gemodel".into(),
            pct(p_good_to_bad),
            pct(p_bad_to_good),
            pct(loss_in_bad),
            pct(loss_in_good),
        ]),
    }
    if p.duplicate_probability > 0.0 {
        args.extend(["duplicate".into(), pct(p.duplicate_probability)]);
    }
    if let Some(bps) = p.rate_limit_bps {
        args.extend(["rate".into(), format!("{}bit", bps.round())]);
    }
    Ok(args)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(spec: &str) -> Result<String, Unsupported> {
        netem_args(&spec.parse().unwrap()).map(|a| a.join(" "))
    }

    #[test]
    fn what_netem_has_translates_and_the_rest_is_refused_by_name() {
        assert_eq!(
            args("delay=50ms,jitter=10ms,loss=1%").unwrap(),
            "delay 50ms 10ms loss random 1%"
        );
        assert_eq!(
            args("delay=50ms,jitter=normal:5ms,loss=ge:0.01:0.2,dup=0.5%,rate=10mbit").unwrap(),
            "delay 50ms 5ms distribution normal loss gemodel 1% 20% 100% 0% duplicate 0.5% rate 10000000bit"
        );
        assert_eq!(
            args("delay=10ms,outage=1s+500ms").unwrap_err().field,
            "outages"
        );
        assert_eq!(
            args("delay=10ms,step=5s:150ms").unwrap_err().field,
            "variation"
        );
        assert_eq!(
            args("delay=10ms,reorder=1%:5ms").unwrap_err().field,
            "reorder_probability"
        );
    }
}

//! The evaluation matrix: which methods, network profiles, tasks and seeds to cross, read from
//! TOML (`deploy/scenarios/matrix.toml`, `deploy/scenarios/matrix-small.toml`), and its run.
//!
//! Every cell is one virtual-time trial ([`sim::trial::run`]): the same station cores
//! the live stations run, over an in-memory link impaired by the profile in each direction.
//! Cells are independent and deterministic for their seed, so they run on as many threads as
//! there are cores and the results come back in the matrix's order, identical from run to run.

use std::str::FromStr;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use control_core::pipeline::Instrument;
use plant::environment::OperatorHand;
use plant::rig::{RigConfig, RigEnvironment};
use protocol::impair::ImpairmentProfile;
use serde::Deserialize;
use sim::trial::{SampleDeadband, TrialMetrics, VirtualTrial};
use station_runtime::compensation::Compensation;
use station_runtime::core::PassivityConfig;
use station_runtime::supervisor::SafetyLimits;

/// A matrix file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Matrix {
    /// Simulated duration of every cell (s).
    #[serde(default = "default_seconds")]
    pub seconds: f64,
    /// Metrics ignore the first this many seconds (first arrival and alignment).
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    /// Seeds: every cell runs once per seed.
    pub seeds: Vec<u64>,
    /// Methods (see [`Method`]): `none`, `cdob`, `tdpa`, `wave`, each optionally with a perceptual
    /// deadband, `cdob+db10` for k = 10 %.
    pub methods: Vec<Method>,
    /// Network profiles, applied in both directions.
    pub profiles: Vec<Profile>,
    /// Tasks.
    pub tasks: Vec<Task>,
}

fn default_seconds() -> f64 {
    10.0
}
fn default_settle_s() -> f64 {
    1.0
}

/// A network profile.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Its name in the report (the research note's: `C50`, `L5`, `5G-Z`…).
    pub id: String,
    /// The impairment in the compact form (`delay=50ms,jitter=10ms,loss=1%`); empty for none.
    #[serde(default)]
    pub impairment: String,
    /// A named profile of `deploy/profiles/` (`toumai-satellite`) in place of `impairment`:
    /// its model, and the data-age bound it implies ([`sim::scenario::named_profile_limits`]).
    #[serde(default)]
    pub profile: Option<String>,
}

impl Profile {
    /// The parsed impairment.
    ///
    /// # Errors
    /// A refused profile, an unknown name, or both forms given.
    pub fn parsed(&self) -> Result<ImpairmentProfile, MatrixError> {
        let refused = |reason: String| MatrixError::Profile {
            id: self.id.clone(),
            reason,
        };
        match &self.profile {
            Some(_) if !self.impairment.trim().is_empty() => {
                Err(refused("give `impairment` or `profile`, not both".into()))
            }
            Some(name) => protocol::profiles::named(name).map_err(|e| refused(e.to_string())),
            None => parse_impairment(&self.id, &self.impairment),
        }
    }

    /// Whether the profile is a constant delay and nothing else (no jitter, loss or outage):
    /// what the report's delay sweeps plot.
    ///
    /// # Errors
    /// A refused profile.
    pub fn constant_delay_ms(&self) -> Result<Option<f64>, MatrixError> {
        let p = self.parsed()?;
        let plain = ImpairmentProfile {
            delay_ms: p.delay_ms,
            seed: p.seed,
            ..ImpairmentProfile::default()
        };
        Ok((p == plain).then_some(p.delay_ms))
    }
}

fn parse_impairment(id: &str, text: &str) -> Result<ImpairmentProfile, MatrixError> {
    if text.trim().is_empty() {
        return Ok(ImpairmentProfile::default());
    }
    text.parse().map_err(|e| MatrixError::Profile {
        id: id.to_owned(),
        reason: format!("{e}"),
    })
}

/// A task: the instrument, what it touches, the operator's motion, and an impairment of its
/// own added to every profile (an outage while in contact).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// Its name in the report.
    pub id: String,
    /// `forceps` or `probe`.
    pub instrument: Instrument,
    /// `free`, `soft` or `hard`.
    pub environment: RigEnvironment,
    /// Operator motion frequency (Hz); the thesis's for the instrument by default.
    #[serde(default)]
    pub frequency_hz: Option<f64>,
    /// Operator peak-to-peak travel (m); the instrument's default otherwise.
    #[serde(default)]
    pub travel_m: Option<f64>,
    /// Added to every profile's impairment, e.g. `outage=4s+500ms`.
    #[serde(default)]
    pub extra_impairment: String,
    /// The operator's hand: a preset (`operator = "grip-relaxed"`) or a table (`operator = {
    /// mass_kg = …, stiffness_n_per_m = …, damping_n_s_per_m = … }`);
    /// Table 4.3's by default.
    #[serde(default)]
    pub operator: OperatorHand,
}

/// A method: a compensation, optionally with the perceptual deadband on both stations'
/// samples. Written `none`, `cdob`, `tdpa`, `wave`, or one of those with `+db<k>` (k in percent).
#[derive(Debug, Clone, PartialEq)]
pub struct Method {
    /// As written in the matrix.
    pub name: String,
    /// The compensation.
    pub compensation: Compensation,
    /// The deadband, if any.
    pub deadband: Option<SampleDeadband>,
}

impl Method {
    /// The method without its deadband (`cdob` for `cdob+db10`).
    #[must_use]
    pub fn base_name(&self) -> &str {
        self.compensation.name()
    }

    /// The deadband's Weber fraction, 0 without one.
    #[must_use]
    pub fn weber_fraction(&self) -> f64 {
        self.deadband.map_or(0.0, |d| d.weber_fraction)
    }
}

impl FromStr for Method {
    type Err = MatrixError;

    fn from_str(name: &str) -> Result<Self, MatrixError> {
        let bad = |reason: String| MatrixError::Method {
            name: name.to_owned(),
            reason,
        };
        let (base, deadband) = match name.split_once('+') {
            Some((base, db)) => {
                let k = db
                    .strip_prefix("db")
                    .and_then(|k| k.parse::<f64>().ok())
                    .filter(|k| *k > 0.0 && *k < 100.0)
                    .ok_or_else(|| bad("expected +db<k> with 0 < k < 100 (percent)".into()))?;
                (base, Some(SampleDeadband::with_weber_fraction(k / 100.0)))
            }
            None => (name, None),
        };
        Ok(Self {
            name: name.to_owned(),
            compensation: Compensation::from_name(base).map_err(bad)?,
            deadband,
        })
    }
}

impl<'de> Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// A matrix that cannot run.
#[derive(Debug, thiserror::Error)]
pub enum MatrixError {
    /// The file is not a matrix.
    #[error("the matrix: {0}")]
    Toml(#[from] toml::de::Error),
    /// A method name is refused.
    #[error("method {name:?}: {reason}")]
    Method {
        /// As written.
        name: String,
        /// Why.
        reason: String,
    },
    /// A profile's impairment is refused.
    #[error("profile {id:?}: {reason}")]
    Profile {
        /// Its id.
        id: String,
        /// Why.
        reason: String,
    },
    /// Something the matrix needs at least one of is empty, or two entries share an id.
    #[error("`{field}`: {reason}")]
    Shape {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// A cell's trial was refused.
    #[error("cell {cell}: {source}")]
    Trial {
        /// Which cell.
        cell: String,
        /// Why.
        source: sim::trial::SimError,
    },
}

impl Matrix {
    /// Reads and checks a matrix.
    ///
    /// # Errors
    /// [`MatrixError`] naming the field and the reason.
    pub fn from_toml(text: &str) -> Result<Self, MatrixError> {
        let m: Self = toml::from_str(text)?;
        m.validate()?;
        Ok(m)
    }

    fn validate(&self) -> Result<(), MatrixError> {
        let shape = |field, reason: &str| MatrixError::Shape {
            field,
            reason: reason.to_owned(),
        };
        if !(self.seconds.is_finite() && self.seconds > 0.0) {
            return Err(shape("seconds", "must be positive"));
        }
        if !(self.settle_s.is_finite() && self.settle_s >= 0.0 && self.settle_s < self.seconds) {
            return Err(shape("settle_s", "must be at least 0 and below `seconds`"));
        }
        for (field, empty) in [
            ("seeds", self.seeds.is_empty()),
            ("methods", self.methods.is_empty()),
            ("profiles", self.profiles.is_empty()),
            ("tasks", self.tasks.is_empty()),
        ] {
            if empty {
                return Err(shape(field, "needs at least one entry"));
            }
        }
        let unique = |field, ids: Vec<&str>| {
            let mut sorted = ids.clone();
            sorted.sort_unstable();
            match sorted.windows(2).find(|w| w[0] == w[1]) {
                Some(w) => Err(shape(field, &format!("{:?} appears twice", w[0]))),
                None => Ok(()),
            }
        };
        unique(
            "methods",
            self.methods.iter().map(|m| m.name.as_str()).collect(),
        )?;
        unique(
            "profiles",
            self.profiles.iter().map(|p| p.id.as_str()).collect(),
        )?;
        unique("tasks", self.tasks.iter().map(|t| t.id.as_str()).collect())?;
        for p in &self.profiles {
            p.parsed()?;
            for t in &self.tasks {
                self.impairment(p, t)?;
            }
        }
        Ok(())
    }

    /// The profile's impairment with the task's added, as text.
    fn impairment_text(p: &Profile, t: &Task) -> String {
        [p.impairment.trim(), t.extra_impairment.trim()]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The profile's impairment with the task's added. A named profile takes only outages
    /// from a task (its model is a file; the task's outage is scheduled on top of it).
    fn impairment(&self, p: &Profile, t: &Task) -> Result<ImpairmentProfile, MatrixError> {
        let id = format!("{} with task {}", p.id, t.id);
        if p.profile.is_none() {
            return parse_impairment(&id, &Self::impairment_text(p, t));
        }
        let mut named = p.parsed()?;
        let extra = parse_impairment(&id, &t.extra_impairment)?;
        let outages_only = ImpairmentProfile {
            outages: extra.outages.clone(),
            ..ImpairmentProfile::default()
        };
        if extra != outages_only {
            return Err(MatrixError::Profile {
                id,
                reason: "a named profile takes only outages from a task's `extra_impairment`"
                    .into(),
            });
        }
        named.outages.extend(extra.outages);
        Ok(named)
    }

    /// The cell whose name ([`Matrix::cell_name`]) is `name`.
    ///
    /// # Errors
    /// No such cell.
    pub fn cell_named(&self, name: &str) -> Result<Cell, MatrixError> {
        self.cells()
            .into_iter()
            .find(|c| self.cell_name(c) == name)
            .ok_or_else(|| MatrixError::Shape {
                field: "cell",
                reason: format!("no cell {name:?} (task/profile/method/seed)"),
            })
    }

    /// A cell as a station scenario (TOML), for running it live: both stations take it with
    /// `--scenario`, and each injects the impairment on its receiving side.
    ///
    /// # Errors
    /// A method with a deadband (the stations send every period).
    pub fn scenario_toml(&self, cell: &Cell) -> Result<String, MatrixError> {
        self.scenario_toml_as(cell, true)
    }

    /// A cell for stations whose network is a relay (`deploy/netem/`): the scenario without an
    /// impairment of its own but with the safety limits the cell runs with (a named profile's
    /// data-age bound), and the impairment for the relay as a profile file's TOML.
    ///
    /// # Errors
    /// As [`Matrix::scenario_toml`], or an impairment that cannot be written.
    pub fn relay_scenario_toml(&self, cell: &Cell) -> Result<(String, String), MatrixError> {
        let trial = self.trial(cell)?;
        let profile = toml::to_string(&trial.impairment).map_err(|e| MatrixError::Shape {
            field: "cell",
            reason: format!("its impairment as a profile file: {e}"),
        })?;
        Ok((self.scenario_toml_as(cell, false)?, profile))
    }

    fn scenario_toml_as(&self, cell: &Cell, impaired: bool) -> Result<String, MatrixError> {
        #[derive(serde::Serialize)]
        struct Scenario {
            instrument: Instrument,
            environment: RigEnvironment,
            seconds: f64,
            settle_s: f64,
            #[serde(skip_serializing_if = "Option::is_none")]
            frequency_hz: Option<f64>,
            #[serde(skip_serializing_if = "Option::is_none")]
            travel_m: Option<f64>,
            operator: OperatorHand,
            #[serde(skip_serializing_if = "String::is_empty")]
            impairment: String,
            #[serde(skip_serializing_if = "Option::is_none")]
            profile: Option<String>,
            seed: u64,
            compensation: Compensation,
            #[serde(skip_serializing_if = "Option::is_none")]
            safety: Option<SafetyLimits>,
        }
        let (t, p, m) = (
            &self.tasks[cell.task],
            &self.profiles[cell.profile],
            &self.methods[cell.method],
        );
        if m.deadband.is_some() {
            return Err(MatrixError::Shape {
                field: "methods",
                reason: format!(
                    "{:?} has a deadband, which runs in virtual time only",
                    m.name
                ),
            });
        }
        if impaired && p.profile.is_some() && !t.extra_impairment.trim().is_empty() {
            return Err(MatrixError::Shape {
                field: "cell",
                reason: format!(
                    "{:?} adds an impairment to the named profile {:?}, which a scenario's \
                     `profile` cannot carry",
                    t.id, p.id
                ),
            });
        }
        toml::to_string(&Scenario {
            instrument: t.instrument,
            environment: t.environment,
            seconds: self.seconds,
            settle_s: self.settle_s,
            frequency_hz: t.frequency_hz,
            travel_m: t.travel_m,
            operator: t.operator,
            impairment: if impaired {
                Self::impairment_text(p, t)
            } else {
                String::new()
            },
            profile: p.profile.clone().filter(|_| impaired),
            seed: cell.seed,
            compensation: m.compensation,
            safety: (!impaired)
                .then(|| self.trial(cell).map(|t| t.limits))
                .transpose()?
                .filter(|l| *l != SafetyLimits::default()),
        })
        .map_err(|e| MatrixError::Shape {
            field: "cell",
            reason: format!("as a scenario: {e}"),
        })
    }

    /// Every cell, in the order of the report: task, profile, method, seed.
    #[must_use]
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for (task, _) in self.tasks.iter().enumerate() {
            for (profile, _) in self.profiles.iter().enumerate() {
                for (method, _) in self.methods.iter().enumerate() {
                    for &seed in &self.seeds {
                        out.push(Cell {
                            task,
                            profile,
                            method,
                            seed,
                        });
                    }
                }
            }
        }
        out
    }

    /// The trial a cell runs.
    ///
    /// # Errors
    /// A refused impairment.
    pub fn trial(&self, cell: &Cell) -> Result<VirtualTrial, MatrixError> {
        let (t, p, m) = (
            &self.tasks[cell.task],
            &self.profiles[cell.profile],
            &self.methods[cell.method],
        );
        let mut rig = RigConfig::thesis(t.instrument, t.environment);
        rig.seconds = self.seconds;
        rig.seed = cell.seed;
        if let Some(f) = t.frequency_hz {
            rig.frequency_hz = f;
        }
        if let Some(travel) = t.travel_m {
            rig.travel_m = travel;
        }
        rig.operator_hand = t.operator;
        let impairment = self.impairment(p, t)?;
        let limits = if p.profile.is_some() {
            sim::scenario::named_profile_limits(&impairment, SafetyLimits::default())
        } else {
            SafetyLimits::default()
        };
        Ok(VirtualTrial {
            rig,
            compensation: m.compensation,
            passivity: PassivityConfig::default(),
            impairment,
            limits,
            seconds: self.seconds,
            settle_s: self.settle_s,
            seed: cell.seed,
            deadband: m.deadband,
        })
    }

    /// `task/profile/method/seed`, for messages.
    #[must_use]
    pub fn cell_name(&self, cell: &Cell) -> String {
        format!(
            "{}/{}/{}/{}",
            self.tasks[cell.task].id,
            self.profiles[cell.profile].id,
            self.methods[cell.method].name,
            cell.seed
        )
    }

    /// Runs every cell on `threads` threads (at least one), calling `progress` after each,
    /// and returns the results in [`Matrix::cells`] order.
    ///
    /// # Errors
    /// The first cell whose trial was refused.
    pub fn run(
        &self,
        threads: usize,
        progress: impl Fn(&Cell) + Sync,
    ) -> Result<Vec<CellResult>, MatrixError> {
        let cells = self.cells();
        let trials = cells
            .iter()
            .map(|c| self.trial(c))
            .collect::<Result<Vec<_>, _>>()?;
        let next = AtomicUsize::new(0);
        let results: Mutex<Vec<Option<Result<TrialMetrics, MatrixError>>>> =
            Mutex::new((0..cells.len()).map(|_| None).collect());
        std::thread::scope(|scope| {
            for _ in 0..threads.max(1) {
                scope.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(cell) = cells.get(i) else { break };
                        let r = sim::trial::run(&trials[i]).map_err(|source| MatrixError::Trial {
                            cell: self.cell_name(cell),
                            source,
                        });
                        results.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
                        progress(cell);
                    }
                });
            }
        });
        let results = results.into_inner().unwrap_or_else(|e| e.into_inner());
        cells
            .into_iter()
            .zip(results)
            .map(|(cell, r)| {
                let metrics = r.expect("every cell ran")?;
                Ok(CellResult { cell, metrics })
            })
            .collect()
    }
}

/// One cell of the matrix: indices into its tasks, profiles and methods, and a seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell {
    /// Index into [`Matrix::tasks`].
    pub task: usize,
    /// Index into [`Matrix::profiles`].
    pub profile: usize,
    /// Index into [`Matrix::methods`].
    pub method: usize,
    /// The seed.
    pub seed: u64,
}

/// A cell and what its trial measured.
#[derive(Debug, Clone, PartialEq)]
pub struct CellResult {
    /// The cell.
    pub cell: Cell,
    /// Its metrics.
    pub metrics: TrialMetrics,
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"
        seconds = 2.0
        seeds = [1]
        methods = ["none", "cdob+db10"]
        [[profiles]]
        id = "C10"
        impairment = "delay=10ms"
        [[tasks]]
        id = "forceps-soft"
        instrument = "forceps"
        environment = "soft"
        operator = { stiffness_n_per_m = 300.0, damping_n_s_per_m = 5.0 }
    "#;

    #[test]
    fn methods_parse_with_and_without_a_deadband() {
        let m: Method = "cdob+db10".parse().unwrap();
        assert_eq!(m.base_name(), "cdob");
        assert!((m.weber_fraction() - 0.1).abs() < 1e-12);
        let m: Method = "tdpa".parse().unwrap();
        assert_eq!(m.compensation, Compensation::Tdpa(Default::default()));
        assert_eq!(m.deadband, None);
        for bad in ["smith", "none+db0", "none+db100", "none+x10", "none+db"] {
            assert!(bad.parse::<Method>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_matrix_crosses_tasks_profiles_methods_and_seeds() {
        let m = Matrix::from_toml(SMALL).unwrap();
        let cells = m.cells();
        assert_eq!(cells.len(), 2);
        assert_eq!(m.cell_name(&cells[1]), "forceps-soft/C10/cdob+db10/1");
        let t = m.trial(&cells[1]).unwrap();
        assert_eq!(t.impairment.delay_ms, 10.0);
        assert!(t.deadband.is_some());
        assert!(
            m.scenario_toml(&cells[1]).is_err(),
            "a deadband cell cannot run live"
        );
        let scenario = m.scenario_toml(&cells[0]).unwrap();
        let parsed = sim::scenario::Scenario::from_toml(&scenario).unwrap();
        let live = parsed.virtual_trial().unwrap();
        let virtual_trial = m.trial(&cells[0]).unwrap();
        assert_eq!(live.impairment, virtual_trial.impairment, "{scenario}");
        assert_eq!(live.compensation, virtual_trial.compensation);
        assert_eq!((live.seconds, live.seed), (2.0, 1));
        assert_eq!(live.rig, virtual_trial.rig, "{scenario}");
        assert_eq!(live.rig.operator_hand.stiffness_n_per_m, 300.0);
        assert_eq!(m.cell_named("forceps-soft/C10/none/1").unwrap(), cells[0]);
    }

    #[test]
    fn a_named_profile_cell_is_the_scenario_it_writes_with_the_profile_s_data_age_bound() {
        let text = SMALL.replace(
            "impairment = \"delay=10ms\"",
            "profile = \"toumai-satellite\"",
        );
        let m = Matrix::from_toml(&text).unwrap();
        let cell = m.cells()[0];
        let virtual_trial = m.trial(&cell).unwrap();
        assert_eq!(
            virtual_trial.impairment,
            protocol::profiles::named("toumai-satellite").unwrap()
        );
        assert_eq!(virtual_trial.limits.expected_round_trip_s, Some(0.632));
        let scenario = m.scenario_toml(&cell).unwrap();
        assert!(
            scenario.contains("profile = \"toumai-satellite\""),
            "{scenario}"
        );
        let live = sim::scenario::Scenario::from_toml(&scenario)
            .unwrap()
            .virtual_trial()
            .unwrap();
        assert_eq!(live.impairment, virtual_trial.impairment);
        assert_eq!(live.limits, virtual_trial.limits);
        // Behind the relay: no impairment of the stations' own, the same limits, and the
        // profile for the relay.
        let (scenario, profile) = m.relay_scenario_toml(&cell).unwrap();
        let behind = sim::scenario::Scenario::from_toml(&scenario)
            .unwrap()
            .virtual_trial()
            .unwrap();
        assert_eq!(
            behind.impairment,
            ImpairmentProfile::default(),
            "{scenario}"
        );
        assert_eq!(behind.limits, virtual_trial.limits, "{scenario}");
        assert_eq!(
            ImpairmentProfile::from_toml(&profile).unwrap(),
            virtual_trial.impairment
        );
        // A task's outage is scheduled on top of the named model; anything else is refused.
        let outage = text.replace(
            "environment = \"soft\"",
            "environment = \"soft\"\nextra_impairment = \"outage=5s+300ms\"",
        );
        let m = Matrix::from_toml(&outage).unwrap();
        let t = m.trial(&m.cells()[0]).unwrap();
        assert_eq!(t.impairment.outages.len(), 1);
        assert_eq!(t.impairment.delay_ms, virtual_trial.impairment.delay_ms);
        assert!(m.scenario_toml(&m.cells()[0]).is_err(), "not one scenario");
        let err = Matrix::from_toml(&outage.replace("outage=5s+300ms", "loss=1%"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("only outages"), "{err}");
        let both = text.replace(
            "profile = \"toumai-satellite\"",
            "profile = \"toumai-satellite\"\nimpairment = \"delay=5ms\"",
        );
        assert!(
            Matrix::from_toml(&both)
                .unwrap_err()
                .to_string()
                .contains("not both")
        );
        let unknown = text.replace("toumai-satellite", "mars-relay");
        assert!(
            Matrix::from_toml(&unknown)
                .unwrap_err()
                .to_string()
                .contains("mars-relay")
        );
    }

    #[test]
    fn a_bad_matrix_names_the_field_and_the_reason() {
        let err = |text: &str| Matrix::from_toml(text).unwrap_err().to_string();
        assert!(
            err(&SMALL.replace("\"none\"", "\"smith\"")).contains("unknown compensation \"smith\""),
            "{}",
            err(&SMALL.replace("\"none\"", "\"smith\""))
        );
        assert!(err(&SMALL.replace("seeds = [1]", "seeds = []")).contains("`seeds`"));
        assert!(err(&SMALL.replace("delay=10ms", "delay=fast")).contains("profile \"C10\""));
        assert!(err(&format!("{SMALL}\ncolour = 1")).contains("colour"));
        assert!(
            err(&SMALL.replace("\"cdob+db10\"", "\"none\"")).contains("\"none\" appears twice")
        );
    }

    #[test]
    fn only_a_pure_delay_is_a_constant_delay() {
        let p = |text: &str| Profile {
            id: "p".into(),
            impairment: text.into(),
            profile: None,
        };
        assert_eq!(p("delay=50ms").constant_delay_ms().unwrap(), Some(50.0));
        assert_eq!(p("").constant_delay_ms().unwrap(), Some(0.0));
        assert_eq!(p("delay=50ms,loss=1%").constant_delay_ms().unwrap(), None);
        assert_eq!(
            p("delay=50ms,jitter=5ms").constant_delay_ms().unwrap(),
            None
        );
    }
}

//! Group statistics for comparing palpation cohorts (thesis §5.2.4 and §5.3.4: the stiffness
//! index of control and cryptorchid testes and tubules, Tables 5.5 and 5.10).
//!
//! Two-sided t-tests (Welch's, Student's pooled-variance, paired) and the one-way ANOVA, with
//! group summaries in the thesis's table shape (n, mean ± SD, range). The statistics are the
//! textbook ones; the p-values come from the t and F distributions' upper tails (`statrs`'s
//! regularised incomplete beta). `tests/scipy_reference.rs` checks every statistic, degree of
//! freedom and p-value against SciPy's `ttest_ind`, `ttest_rel` and `f_oneway` to 1e-6
//! (`tests/reference/scipy_stats.py` produced the values).
//!
//! Why Welch's by default: the cohorts' spreads differ (Table 5.5: SD 0.31 against 0.13 N/m),
//! and Student's test assumes they are equal.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, FisherSnedecor, StudentsT};

/// A test that cannot be computed from the groups given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// A group has too few values for the test.
    #[error("group {group:?} has {n} values; the test needs at least {need}")]
    TooFew {
        /// The group's name.
        group: String,
        /// How many values it has.
        n: usize,
        /// How many the test needs.
        need: usize,
    },
    /// A value is NaN or infinite.
    #[error("group {group:?}: value {index} is not finite")]
    NonFinite {
        /// The group's name.
        group: String,
        /// Its position in the group.
        index: usize,
    },
    /// The test takes a fixed number of groups.
    #[error("{test} compares {need} groups, got {got}")]
    GroupCount {
        /// The test.
        test: &'static str,
        /// How many it takes (at least, for the ANOVA).
        need: usize,
        /// How many were given.
        got: usize,
    },
    /// A paired test's groups differ in length.
    #[error("a paired test needs groups of equal length: {a} against {b}")]
    Unpaired {
        /// First group's length.
        a: usize,
        /// Second group's length.
        b: usize,
    },
    /// Every value is the same within the groups, so the statistic is undefined.
    #[error("the groups have no variance: the statistic is undefined")]
    NoVariance,
}

/// A named group of values.
#[derive(Debug, Clone, Copy)]
pub struct Group<'a> {
    /// Its name in errors and summaries.
    pub name: &'a str,
    /// Its values.
    pub values: &'a [f64],
}

/// A group in the thesis's table shape (Tables 5.5 and 5.10).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupSummary {
    /// The group's name.
    pub name: String,
    /// Number of values.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1 in the denominator); 0 for a single value.
    pub sd: f64,
    /// Smallest value (unknown for a group given only as a summary).
    pub min: Option<f64>,
    /// Largest value (likewise).
    pub max: Option<f64>,
}

/// A group as a published summary (n, mean, SD), for recomputing a table's tests from its
/// rows (`telehaptic-design stats --summaries`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Moments<'a> {
    /// Its name in errors and summaries.
    pub name: &'a str,
    /// Number of values.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1).
    pub sd: f64,
}

impl Moments<'_> {
    fn of<'a>(g: &Group<'a>) -> Moments<'a> {
        let n = g.values.len();
        Moments {
            name: g.name,
            n,
            mean: mean(g.values),
            sd: if n > 1 {
                variance(g.values).sqrt()
            } else {
                0.0
            },
        }
    }

    fn checked(&self, need: usize) -> Result<(), StatsError> {
        if self.n < need {
            return Err(StatsError::TooFew {
                group: self.name.to_owned(),
                n: self.n,
                need,
            });
        }
        if !self.mean.is_finite() || !self.sd.is_finite() || self.sd < 0.0 {
            return Err(StatsError::NonFinite {
                group: self.name.to_owned(),
                index: 0,
            });
        }
        Ok(())
    }

    fn variance(&self) -> f64 {
        self.sd * self.sd
    }

    fn summary(&self) -> GroupSummary {
        GroupSummary {
            name: self.name.to_owned(),
            n: self.n,
            mean: self.mean,
            sd: self.sd,
            min: None,
            max: None,
        }
    }
}

/// Which test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TestKind {
    /// Welch's unequal-variance two-sample t-test.
    Welch,
    /// Student's pooled-variance two-sample t-test.
    Student,
    /// The paired t-test on the differences.
    Paired,
    /// The one-way analysis of variance.
    Anova,
}

/// A test's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TestResult {
    /// The test.
    pub test: TestKind,
    /// `t` for the t-tests (first group minus second), `F` for the ANOVA.
    pub statistic: f64,
    /// Degrees of freedom: one value for a t-test (Welch–Satterthwaite's, not an integer, for
    /// Welch's), numerator and denominator for the ANOVA.
    pub df: Vec<f64>,
    /// Two-sided for the t-tests, upper tail for the ANOVA.
    pub p_value: f64,
    /// The groups compared.
    pub groups: Vec<GroupSummary>,
}

fn checked(g: &Group<'_>, need: usize) -> Result<(), StatsError> {
    if g.values.len() < need {
        return Err(StatsError::TooFew {
            group: g.name.to_owned(),
            n: g.values.len(),
            need,
        });
    }
    match g.values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(StatsError::NonFinite {
            group: g.name.to_owned(),
            index,
        }),
        None => Ok(()),
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Sum of squared deviations from the mean.
fn squares(v: &[f64]) -> f64 {
    let m = mean(v);
    v.iter().map(|x| (x - m).powi(2)).sum()
}

/// Sample variance (n − 1).
fn variance(v: &[f64]) -> f64 {
    squares(v) / (v.len() as f64 - 1.0)
}

/// The summary of one group.
///
/// # Errors
/// An empty group or a non-finite value.
pub fn summarise(g: &Group<'_>) -> Result<GroupSummary, StatsError> {
    checked(g, 1)?;
    let n = g.values.len();
    Ok(GroupSummary {
        name: g.name.to_owned(),
        n,
        mean: mean(g.values),
        sd: if n > 1 {
            variance(g.values).sqrt()
        } else {
            0.0
        },
        min: Some(g.values.iter().copied().fold(f64::INFINITY, f64::min)),
        max: Some(g.values.iter().copied().fold(f64::NEG_INFINITY, f64::max)),
    })
}

/// Two-sided p-value of `t` on `df` degrees of freedom: `2 P(T > |t|)`.
fn two_sided_p(t: f64, df: f64) -> Result<f64, StatsError> {
    let dist = StudentsT::new(0.0, 1.0, df).map_err(|_| StatsError::NoVariance)?;
    Ok((2.0 * dist.sf(t.abs())).min(1.0))
}

fn t_result(
    test: TestKind,
    t: f64,
    df: f64,
    groups: Vec<GroupSummary>,
) -> Result<TestResult, StatsError> {
    if !t.is_finite() {
        return Err(StatsError::NoVariance);
    }
    Ok(TestResult {
        test,
        statistic: t,
        df: vec![df],
        p_value: two_sided_p(t, df)?,
        groups,
    })
}

fn summaries(groups: &[Group<'_>]) -> Result<Vec<GroupSummary>, StatsError> {
    groups.iter().map(summarise).collect()
}

/// Welch's t-test: `t = (x̄_a − x̄_b)/√(s_a²/n_a + s_b²/n_b)` on the Welch–Satterthwaite degrees
/// of freedom `(s_a²/n_a + s_b²/n_b)² / [(s_a²/n_a)²/(n_a − 1) + (s_b²/n_b)²/(n_b − 1)]`.
///
/// # Errors
/// Fewer than two values in a group, a non-finite value, or no variance at all.
pub fn welch(a: &Group<'_>, b: &Group<'_>) -> Result<TestResult, StatsError> {
    checked(a, 2)?;
    checked(b, 2)?;
    let (t, df) = welch_t(&Moments::of(a), &Moments::of(b))?;
    t_result(TestKind::Welch, t, df, summaries(&[*a, *b])?)
}

/// [`welch`] from two groups' summaries.
///
/// # Errors
/// As [`welch`].
pub fn welch_from_summaries(a: &Moments<'_>, b: &Moments<'_>) -> Result<TestResult, StatsError> {
    let (t, df) = welch_t(a, b)?;
    t_result(TestKind::Welch, t, df, vec![a.summary(), b.summary()])
}

fn welch_t(a: &Moments<'_>, b: &Moments<'_>) -> Result<(f64, f64), StatsError> {
    a.checked(2)?;
    b.checked(2)?;
    let (na, nb) = (a.n as f64, b.n as f64);
    let (va, vb) = (a.variance() / na, b.variance() / nb);
    let t = (a.mean - b.mean) / (va + vb).sqrt();
    let df = (va + vb).powi(2) / (va.powi(2) / (na - 1.0) + vb.powi(2) / (nb - 1.0));
    Ok((t, df))
}

/// Student's t-test with the pooled variance `s_p² = [(n_a − 1)s_a² + (n_b − 1)s_b²]/(n_a + n_b − 2)`:
/// `t = (x̄_a − x̄_b)/(s_p √(1/n_a + 1/n_b))` on `n_a + n_b − 2` degrees of freedom.
///
/// # Errors
/// Fewer than two values in a group, a non-finite value, or no variance at all.
pub fn student(a: &Group<'_>, b: &Group<'_>) -> Result<TestResult, StatsError> {
    checked(a, 2)?;
    checked(b, 2)?;
    let (t, df) = student_t(&Moments::of(a), &Moments::of(b))?;
    t_result(TestKind::Student, t, df, summaries(&[*a, *b])?)
}

/// [`student`] from two groups' summaries.
///
/// # Errors
/// As [`student`].
pub fn student_from_summaries(a: &Moments<'_>, b: &Moments<'_>) -> Result<TestResult, StatsError> {
    let (t, df) = student_t(a, b)?;
    t_result(TestKind::Student, t, df, vec![a.summary(), b.summary()])
}

fn student_t(a: &Moments<'_>, b: &Moments<'_>) -> Result<(f64, f64), StatsError> {
    a.checked(2)?;
    b.checked(2)?;
    let (na, nb) = (a.n as f64, b.n as f64);
    let df = na + nb - 2.0;
    let pooled = ((na - 1.0) * a.variance() + (nb - 1.0) * b.variance()) / df;
    let t = (a.mean - b.mean) / (pooled * (1.0 / na + 1.0 / nb)).sqrt();
    Ok((t, df))
}

/// The paired t-test on `d_i = a_i − b_i`: `t = d̄/(s_d/√n)` on `n − 1` degrees of freedom.
///
/// # Errors
/// Groups of different length or fewer than two pairs, a non-finite value, or differences
/// that are all equal.
pub fn paired(a: &Group<'_>, b: &Group<'_>) -> Result<TestResult, StatsError> {
    if a.values.len() != b.values.len() {
        return Err(StatsError::Unpaired {
            a: a.values.len(),
            b: b.values.len(),
        });
    }
    checked(a, 2)?;
    checked(b, 2)?;
    let d: Vec<f64> = a.values.iter().zip(b.values).map(|(x, y)| x - y).collect();
    let n = d.len() as f64;
    let t = mean(&d) / (variance(&d) / n).sqrt();
    t_result(TestKind::Paired, t, n - 1.0, summaries(&[*a, *b])?)
}

/// The one-way ANOVA over `k ≥ 2` groups of `N` values in all: `F = [SS_between/(k − 1)] /
/// [SS_within/(N − k)]`, with `SS_between = Σ n_g (x̄_g − x̄)²` and `SS_within = Σ_g Σ (x − x̄_g)²`;
/// the p-value is `P(F_{k−1, N−k} > F)`.
///
/// # Errors
/// Fewer than two groups, an empty group, no degrees of freedom within the groups, a
/// non-finite value, or no variance within the groups.
pub fn one_way_anova(groups: &[Group<'_>]) -> Result<TestResult, StatsError> {
    for g in groups {
        checked(g, 1)?;
    }
    let moments: Vec<Moments<'_>> = groups.iter().map(Moments::of).collect();
    let (f, df1, df2, p) = anova_f(&moments)?;
    Ok(TestResult {
        test: TestKind::Anova,
        statistic: f,
        df: vec![df1, df2],
        p_value: p,
        groups: summaries(groups)?,
    })
}

/// [`one_way_anova`] from the groups' summaries: `SS_within = Σ (n_g − 1) s_g²`, the rest the
/// same (thesis Table 5.3 is such a table).
///
/// # Errors
/// As [`one_way_anova`].
pub fn one_way_anova_from_summaries(groups: &[Moments<'_>]) -> Result<TestResult, StatsError> {
    let (f, df1, df2, p) = anova_f(groups)?;
    Ok(TestResult {
        test: TestKind::Anova,
        statistic: f,
        df: vec![df1, df2],
        p_value: p,
        groups: groups.iter().map(Moments::summary).collect(),
    })
}

fn anova_f(groups: &[Moments<'_>]) -> Result<(f64, f64, f64, f64), StatsError> {
    if groups.len() < 2 {
        return Err(StatsError::GroupCount {
            test: "the one-way ANOVA",
            need: 2,
            got: groups.len(),
        });
    }
    for g in groups {
        g.checked(1)?;
    }
    let k = groups.len() as f64;
    let total: usize = groups.iter().map(|g| g.n).sum();
    let n = total as f64;
    if total <= groups.len() {
        return Err(StatsError::TooFew {
            group: "all groups together".into(),
            n: total,
            need: groups.len() + 1,
        });
    }
    let grand = groups.iter().map(|g| g.n as f64 * g.mean).sum::<f64>() / n;
    let between: f64 = groups
        .iter()
        .map(|g| g.n as f64 * (g.mean - grand).powi(2))
        .sum();
    let within: f64 = groups
        .iter()
        .map(|g| (g.n as f64 - 1.0) * g.variance())
        .sum();
    let (df1, df2) = (k - 1.0, n - k);
    let f = (between / df1) / (within / df2);
    if !f.is_finite() {
        return Err(StatsError::NoVariance);
    }
    let dist = FisherSnedecor::new(df1, df2).map_err(|_| StatsError::NoVariance)?;
    Ok((f, df1, df2, dist.sf(f)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g<'a>(name: &'a str, values: &'a [f64]) -> Group<'a> {
        Group { name, values }
    }

    #[test]
    fn table_5_3_reproduces_from_its_own_rows() {
        // Thesis Table 5.3: the control group's stiffness by experimental day (n, mean ± SD);
        // printed p = 0.5341 (and "p = 0.53" in the text).
        let day = |name, n, mean, sd| Moments { name, n, mean, sd };
        let days = [
            day("1st", 2, 1.674, 0.458),
            day("2nd", 3, 1.432, 0.335),
            day("3rd", 3, 1.594, 0.271),
            day("4th", 7, 1.354, 0.288),
        ];
        let r = one_way_anova_from_summaries(&days).unwrap();
        assert_eq!(r.df, vec![3.0, 11.0]);
        assert!((r.statistic - 0.77).abs() < 0.005, "F = {}", r.statistic);
        assert!((r.p_value - 0.535).abs() < 0.0015, "p = {}", r.p_value);
        assert_eq!(r.groups[0].min, None);
    }

    #[test]
    fn from_values_and_from_their_summaries_the_tests_agree() {
        let (a, b, c) = (
            [1.0, 2.0, 4.0, 4.5],
            [3.0, 5.0, 5.5, 7.0, 9.0],
            [2.0, 2.5, 8.0],
        );
        let groups = [g("a", &a), g("b", &b), g("c", &c)];
        let m: Vec<Moments<'_>> = groups.iter().map(Moments::of).collect();
        let close = |x: TestResult, y: TestResult| {
            (x.statistic - y.statistic).abs() < 1e-12
                && (x.p_value - y.p_value).abs() < 1e-12
                && x.df == y.df
        };
        let (ga, gb) = (&groups[0], &groups[1]);
        assert!(close(
            welch(ga, gb).unwrap(),
            welch_from_summaries(&m[0], &m[1]).unwrap()
        ));
        assert!(close(
            student(ga, gb).unwrap(),
            student_from_summaries(&m[0], &m[1]).unwrap()
        ));
        assert!(close(
            one_way_anova(&groups).unwrap(),
            one_way_anova_from_summaries(&m).unwrap()
        ));
    }

    #[test]
    fn a_summary_is_the_thesis_table_row() {
        let s = summarise(&g("control", &[1.0, 2.0, 3.0, 6.0])).unwrap();
        assert_eq!((s.n, s.mean, s.min, s.max), (4, 3.0, Some(1.0), Some(6.0)));
        // Σ(x − 3)² = 4 + 1 + 0 + 9 = 14 over n − 1 = 3.
        assert!((s.sd - (14.0_f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(summarise(&g("one", &[2.5])).unwrap().sd, 0.0);
    }

    #[test]
    fn identical_groups_differ_by_nothing_and_swapped_groups_flip_the_sign() {
        let a = [1.0, 2.0, 4.0];
        let b = [3.0, 5.0, 5.5, 7.0];
        let same = welch(&g("a", &a), &g("a2", &a)).unwrap();
        assert_eq!(same.statistic, 0.0);
        assert!((same.p_value - 1.0).abs() < 1e-12, "{}", same.p_value);
        for test in [welch, student] {
            let ab = test(&g("a", &a), &g("b", &b)).unwrap();
            let ba = test(&g("b", &b), &g("a", &a)).unwrap();
            assert_eq!(ab.statistic, -ba.statistic);
            assert_eq!(ab.p_value, ba.p_value);
            assert!(ab.statistic < 0.0 && ab.p_value > 0.0 && ab.p_value < 1.0);
        }
    }

    #[test]
    fn with_equal_sizes_and_spreads_welch_and_student_agree() {
        // Equal n and equal variance: the two statistics and the degrees of freedom coincide.
        let a = [1.0, 2.0, 3.0];
        let b = [4.0, 5.0, 6.0];
        let (w, s) = (
            welch(&g("a", &a), &g("b", &b)).unwrap(),
            student(&g("a", &a), &g("b", &b)).unwrap(),
        );
        assert!((w.statistic - s.statistic).abs() < 1e-12);
        assert!((w.df[0] - 4.0).abs() < 1e-12 && s.df[0] == 4.0);
        // t = −3/√(1/3 + 1/3) = −3.674…; two-sided p on 4 df.
        assert!((s.statistic + 3.0 / (2.0_f64 / 3.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_refused_by_name() {
        let ok = [1.0, 2.0];
        assert_eq!(
            welch(&g("crypt", &[1.0]), &g("control", &ok)).unwrap_err(),
            StatsError::TooFew {
                group: "crypt".into(),
                n: 1,
                need: 2
            }
        );
        assert_eq!(
            student(&g("control", &[1.0, f64::NAN]), &g("crypt", &ok)).unwrap_err(),
            StatsError::NonFinite {
                group: "control".into(),
                index: 1
            }
        );
        assert_eq!(
            paired(&g("a", &[1.0, 2.0, 3.0]), &g("b", &ok)).unwrap_err(),
            StatsError::Unpaired { a: 3, b: 2 }
        );
        assert_eq!(
            welch(&g("a", &[1.0, 1.0]), &g("b", &[2.0, 2.0])).unwrap_err(),
            StatsError::NoVariance
        );
        assert!(matches!(
            one_way_anova(&[g("a", &ok)]).unwrap_err(),
            StatsError::GroupCount { got: 1, .. }
        ));
        assert!(matches!(
            one_way_anova(&[g("a", &[1.0]), g("b", &[2.0])]).unwrap_err(),
            StatsError::TooFew { .. }
        ));
    }

    #[test]
    fn an_anova_of_two_groups_is_the_square_of_students_t() {
        let a = [1.46, 1.12, 1.83, 1.71];
        let b = [0.40, 0.28, 0.55];
        let t = student(&g("a", &a), &g("b", &b)).unwrap();
        let f = one_way_anova(&[g("a", &a), g("b", &b)]).unwrap();
        assert!((f.statistic - t.statistic.powi(2)).abs() < 1e-9 * f.statistic);
        assert!((f.p_value - t.p_value).abs() < 1e-12, "{f:?} {t:?}");
        assert_eq!(f.df, vec![1.0, 5.0]);
    }
}

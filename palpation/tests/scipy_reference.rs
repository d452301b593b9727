//! Every statistic, degree of freedom and p-value of `palpation::stats` against SciPy's, on the
//! fixed data sets of `tests/reference/scipy_stats.py` (its output, `scipy_stats.json`, is
//! committed beside it with the SciPy version that produced it).

use palpation::stats::{Group, TestResult, one_way_anova, paired, student, welch};
use serde_json::Value;

const TOLERANCE: f64 = 1e-6;

fn values(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array of numbers")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

fn close(what: &str, ours: f64, scipy: f64) {
    assert!(
        (ours - scipy).abs() <= TOLERANCE,
        "{what}: ours {ours:e}, SciPy {scipy:e}"
    );
}

#[test]
fn t_tests_and_anova_agree_with_scipy() {
    let reference: Value =
        serde_json::from_str(include_str!("reference/scipy_stats.json")).unwrap();
    let cases = reference["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 8, "every case of the script");
    let mut tests_seen = std::collections::BTreeSet::new();
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let test = case["test"].as_str().unwrap();
        let groups = case["groups"].as_object().unwrap();
        let data: Vec<(String, Vec<f64>)> =
            groups.iter().map(|(k, v)| (k.clone(), values(v))).collect();
        let g: Vec<Group<'_>> = data
            .iter()
            .map(|(k, v)| Group { name: k, values: v })
            .collect();
        let ours: TestResult = match test {
            "welch" => welch(&g[0], &g[1]),
            "student" => student(&g[0], &g[1]),
            "paired" => paired(&g[0], &g[1]),
            "anova" => one_way_anova(&g),
            other => panic!("unknown test {other}"),
        }
        .unwrap_or_else(|e| panic!("{name}/{test}: {e}"));
        let what = format!("{name}/{test}");
        close(
            &format!("{what} statistic"),
            ours.statistic,
            case["statistic"].as_f64().unwrap(),
        );
        let p = case["p_value"].as_f64().unwrap();
        close(&format!("{what} p-value"), ours.p_value, p);
        // Far in the tail an absolute 1e-6 says nothing: the relative error too.
        assert!(
            (ours.p_value - p).abs() <= TOLERANCE * p,
            "{what} p-value: ours {:e}, SciPy {p:e}",
            ours.p_value
        );
        let df = match &case["df"] {
            Value::Array(_) => values(&case["df"]),
            v => vec![v.as_f64().unwrap()],
        };
        assert_eq!(ours.df.len(), df.len(), "{what}");
        for (o, s) in ours.df.iter().zip(&df) {
            close(&format!("{what} df"), *o, *s);
        }
        tests_seen.insert(test.to_owned());
    }
    assert_eq!(
        tests_seen.into_iter().collect::<Vec<_>>(),
        ["anova", "paired", "student", "welch"]
    );
}

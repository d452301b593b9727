//! The shipped small matrix (`deploy/scenarios/matrix-small.toml`), run as a user runs it:
//! its CSV is deterministic, and the headline claims it can check at small scale hold, so a
//! regression in a method, the deadband or the metrics fails CI.

use evaluation::matrix::{CellResult, Matrix};
use evaluation::report::{CSV_HEADER, write_csv, write_report};

fn matrix() -> Matrix {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../deploy/scenarios/matrix-small.toml"
    );
    Matrix::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn cell<'a>(
    m: &Matrix,
    results: &'a [CellResult],
    method: &str,
    profile: &str,
) -> &'a sim::trial::TrialMetrics {
    &results
        .iter()
        .find(|r| {
            m.methods[r.cell.method].name == method && m.profiles[r.cell.profile].id == profile
        })
        .unwrap_or_else(|| panic!("no cell {method}/{profile}"))
        .metrics
}

fn aligned_pct(m: &sim::trial::TrialMetrics) -> f64 {
    100.0 * m.position_rms_error_aligned_m / m.motion_amplitude_m
}

#[test]
fn the_small_matrix_is_deterministic_and_its_headline_claims_hold() {
    let m = matrix();
    let dir = tempfile::tempdir().unwrap();
    let first = m.run(2, |_| {}).unwrap();
    let second = m.run(1, |_| {}).unwrap();
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    write_csv(&m, &first, &a).unwrap();
    write_csv(&m, &second, &b).unwrap();
    let csv = std::fs::read_to_string(&a).unwrap();
    assert_eq!(
        csv,
        std::fs::read_to_string(&b).unwrap(),
        "two runs (on 2 and 1 threads) give identical CSV"
    );
    let header = csv.lines().next().unwrap();
    assert_eq!(header, CSV_HEADER.join(","));
    assert!(header.starts_with(
        "method,profile,task,seed,stable,verdict,first_fault_s,position_rms_error_m,position_rms_error_aligned_m"
    ));
    assert_eq!(csv.lines().count(), 1 + m.cells().len());

    // CDOB tracks better than the uncompensated law at 10 and at 100 ms.
    for profile in ["C10", "C100"] {
        let (none, cdob) = (
            cell(&m, &first, "none", profile),
            cell(&m, &first, "cdob", profile),
        );
        assert!(none.stable && cdob.stable, "{profile}: {none:?} {cdob:?}");
        assert!(
            aligned_pct(cdob) < aligned_pct(none),
            "{profile}: cdob {:.2} % against none {:.2} %",
            aligned_pct(cdob),
            aligned_pct(none)
        );
    }
    // The deadband at k = 10 % sends far fewer packets at little cost in force.
    let (none, db) = (
        cell(&m, &first, "none", "C10"),
        cell(&m, &first, "none+db10", "C10"),
    );
    assert_eq!(none.packet_reduction, 0.0);
    assert!(db.packet_reduction >= 0.85, "{db:?}");
    assert!(
        db.force_rms_error_aligned_n <= 2.0 * none.force_rms_error_aligned_n,
        "db10 {} N against none {} N",
        db.force_rms_error_aligned_n,
        none.force_rms_error_aligned_n
    );
    // The passivity controller damps only when its observer sees energy generated.
    let tdpa = cell(&m, &first, "tdpa", "C10");
    assert_eq!(
        none.damping_energy_j, 0.0,
        "the controller is off in `none`"
    );
    assert!(tdpa.stable, "{tdpa:?}");

    // The report answers from the cells.
    write_report(&m, &first, dir.path(), "test", 0.0).unwrap();
    let report = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    for section in [
        "Where `none` loses stability",
        "Most transparent",
        "Stable at 400 ms one way with 5 % loss",
        "Perceptual deadband, k = 10 %",
        "Against the literature",
        "The recommendation",
        "The network two-port",
    ] {
        assert!(report.contains(section), "{section}:\n{report}");
    }
    let svg = std::fs::read_to_string(dir.path().join("plots/forceps-soft-delay.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("polyline"), "{svg}");
}

#[test]
fn every_shipped_matrix_loads() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("matrix")
        {
            let m = Matrix::from_toml(&std::fs::read_to_string(&path).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!m.cells().is_empty());
            for cell in m.cells() {
                m.trial(&cell)
                    .unwrap_or_else(|e| panic!("{}: {e}", m.cell_name(&cell)));
            }
            n += 1;
        }
    }
    assert_eq!(n, 2, "matrix.toml and matrix-small.toml");
}

//! Writing and reading recordings end to end.

use std::collections::BTreeMap;

use crate::read::{read_recording, write_periods_csv};
use crate::record::{TransitionEvent, example_palpation, example_record};
use crate::writer::RecordingWriter;

fn metadata() -> crate::record::RecordingMetadata {
    BTreeMap::from([(
        "trial".to_owned(),
        BTreeMap::from([("scenario".to_owned(), "instrument = \"forceps\"".to_owned())]),
    )])
}

#[test]
fn a_recording_never_truncates_a_file_or_follows_a_symlink() {
    let dir = tempfile::tempdir().unwrap();
    let existing = dir.path().join("kept.mcap");
    std::fs::write(&existing, b"an earlier trial").unwrap();
    let err = RecordingWriter::create(&existing, &metadata()).unwrap_err();
    assert!(err.to_string().contains("exists"), "{err}");
    assert_eq!(std::fs::read(&existing).unwrap(), b"an earlier trial");
    // A symlink planted at the name, pointing at a file that exists or at none.
    let target = dir.path().join("victim");
    std::fs::write(&target, b"precious").unwrap();
    for (name, to) in [
        ("a.mcap", target.clone()),
        ("b.mcap", dir.path().join("nowhere")),
    ] {
        let link = dir.path().join(name);
        std::os::unix::fs::symlink(&to, &link).unwrap();
        assert!(
            RecordingWriter::create(&link, &metadata()).is_err(),
            "{name}"
        );
    }
    assert_eq!(std::fs::read(&target).unwrap(), b"precious");
    assert!(!dir.path().join("nowhere").exists());
}

#[test]
fn a_finished_recording_reads_back_every_period_event_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    let mut w = RecordingWriter::create(&path, &metadata()).unwrap();
    for p in 0..2_500 {
        w.write_period(&example_record(p)).unwrap();
        if p % 1_000 == 999 {
            w.flush().unwrap();
        }
    }
    w.write_event(&TransitionEvent {
        time_ns: 5,
        period: 1,
        from: "aligning",
        to: "engaged",
        reason: None,
    })
    .unwrap();
    let counts = w.finish().unwrap();
    assert_eq!((counts.periods, counts.events), (2_500, 1));
    let r = read_recording(&path).unwrap();
    assert!(r.finished);
    assert_eq!(r.truncated, None);
    assert_eq!(r.periods.len(), 2_500);
    assert_eq!(r.periods[1234]["period"], 1234);
    assert_eq!(r.periods[0]["position_m"], 1e-3);
    assert_eq!(r.events[0]["to"], "engaged");
    assert_eq!(r.metadata["trial"]["scenario"], "instrument = \"forceps\"");
}

#[test]
fn an_abandoned_recording_keeps_everything_up_to_its_last_flush() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let mut w = RecordingWriter::create(&path, &metadata()).unwrap();
    for p in 0..1_500 {
        w.write_period(&example_record(p)).unwrap();
        if p == 999 {
            w.flush().unwrap();
        }
    }
    // What a kill leaves: the bytes on disk now, without the unflushed chunk or a footer.
    let on_disk = std::fs::read(&path).unwrap();
    let copy = dir.path().join("copy.mcap");
    std::fs::write(&copy, &on_disk).unwrap();
    drop(w);
    let r = read_recording(&copy).unwrap();
    assert!(!r.finished);
    assert_eq!(r.periods.len(), 1_000);
    assert_eq!(r.periods[999]["period"], 999);
    assert_eq!(r.metadata["trial"].len(), 1);
}

#[test]
fn csv_export_has_the_schema_columns_and_empty_cells_for_nulls() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    let mut w = RecordingWriter::create(&path, &metadata()).unwrap();
    w.write_period(&example_record(3)).unwrap();
    w.finish().unwrap();
    let mut out = Vec::new();
    write_periods_csv(&read_recording(&path).unwrap(), &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), crate::record::PERIOD_FIELDS.len());
    assert_eq!(row.len(), header.len());
    let cell = |name| row[header.iter().position(|h| *h == name).unwrap()];
    assert_eq!(cell("state"), "engaged");
    assert_eq!(cell("rtt_s"), "");
    assert_eq!(cell("period"), "3");
    assert_eq!(cell("position_m").parse::<f64>().unwrap(), 1e-3);
    assert!(lines.next().is_none());
}

#[test]
fn a_palpation_recording_reads_back_its_channel_and_exports_it_as_csv() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.mcap");
    let mut w = RecordingWriter::create(&path, &metadata()).unwrap();
    for p in 0..300 {
        w.write_palpation(&example_palpation(p)).unwrap();
    }
    assert_eq!(w.finish().unwrap().palpation, 300);
    let r = read_recording(&path).unwrap();
    assert_eq!((r.periods.len(), r.palpation.len()), (0, 300));
    assert_eq!(r.palpation[7]["period"], 7);
    assert_eq!(r.palpation[0]["phase"], "push");
    assert_eq!(r.palpation[0]["fault"], serde_json::Value::Null);
    let mut out = Vec::new();
    write_periods_csv(&r, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let names: Vec<&str> = crate::record::PALPATION_FIELDS
        .iter()
        .map(|f| f.0)
        .collect();
    assert_eq!(header, names);
    assert_eq!(text.lines().count(), 301);
}

#[test]
fn garbage_is_refused_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("junk.mcap");
    std::fs::write(&path, b"not an mcap file at all").unwrap();
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(e.contains("junk.mcap"), "{e}");
}

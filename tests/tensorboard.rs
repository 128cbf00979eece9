//! Our TensorBoard event files against TensorBoard's own reader.
//!
//! `tests/fixtures/tensorboard/tb/` is what `opac train --tensorboard` wrote for a short
//! OPAC run on PointReach-v0 that was stopped at step 1,000 as if killed and resumed
//! from its checkpoint at 800; `read.json` is what tensorboard 2.20.0 made of it
//! (`scripts/record-tensorboard.sh`, hand-run in a throwaway venv): each record's offset,
//! length and masked CRC-32Cs, and every scalar its `EventAccumulator` loaded, by tag.

mod fixture_support;

use fixture_support::{fixtures_dir, read_json};
use opac::tensorboard::{event_files, frame, masked_crc32c, read_events, read_records};
use serde_json::Value;
use std::collections::BTreeMap;

fn fixture() -> (std::path::PathBuf, Value) {
    let dir = fixtures_dir().join("tensorboard");
    let read = read_json(&dir.join("read.json"));
    (dir.join("tb"), read)
}

#[test]
fn our_records_and_checksums_are_those_tensorboard_read() {
    let (tb, read) = fixture();
    let files = event_files(&tb).unwrap();
    let recorded = read["files"].as_array().unwrap();
    assert_eq!(files.len(), recorded.len());
    for (path, rec) in files.iter().zip(recorded) {
        assert_eq!(
            path.file_name().unwrap().to_str(),
            rec["name"].as_str(),
            "file order"
        );
        let bytes = std::fs::read(path).unwrap();
        let ours = read_records(&bytes).unwrap();
        let theirs = rec["records"].as_array().unwrap();
        assert_eq!(ours.len(), theirs.len(), "{}", path.display());
        let mut at = 0usize;
        for (payload, r) in ours.iter().zip(theirs) {
            assert_eq!(r["offset"].as_u64(), Some(at as u64));
            assert_eq!(r["length"].as_u64(), Some(payload.len() as u64));
            let len = (payload.len() as u64).to_le_bytes();
            assert_eq!(r["length_crc"].as_u64(), Some(masked_crc32c(&len) as u64));
            assert_eq!(r["data_crc"].as_u64(), Some(masked_crc32c(payload) as u64));
            at += payload.len() + 16;
        }
        assert_eq!(at, bytes.len());
    }
}

#[test]
fn every_scalar_we_wrote_is_one_tensorboard_read_at_its_step() {
    let (tb, read) = fixture();
    let mut ours: BTreeMap<String, Vec<(i64, f32)>> = BTreeMap::new();
    for path in event_files(&tb).unwrap() {
        for e in read_events(&path).unwrap() {
            for (tag, v) in e.scalars {
                ours.entry(tag).or_default().push((e.step, v));
            }
        }
    }
    let theirs: BTreeMap<String, Vec<(i64, f32)>> = read["scalars"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(tag, points)| {
            let points = points
                .as_array()
                .unwrap()
                .iter()
                .map(|p| (p[0].as_i64().unwrap(), p[1].as_f64().unwrap() as f32))
                .collect();
            (tag.clone(), points)
        })
        .collect();
    assert_eq!(ours, theirs);
    // Across the resume: each tag's steps rise, none twice, and the steps the resumed
    // run did again (after the checkpoint at 800) are there once.
    for (tag, points) in &theirs {
        assert!(
            points.windows(2).all(|w| w[0].0 < w[1].0),
            "{tag}: {points:?}"
        );
    }
    let steps = |tag: &str| -> Vec<i64> { theirs[tag].iter().map(|p| p.0).collect() };
    assert_eq!(steps("eval/mean_return"), [400, 800, 1200]);
    assert_eq!(
        steps("losses/qf_loss"),
        (300..=1200).step_by(100).collect::<Vec<i64>>()
    );
    assert_eq!(steps("charts/SPS"), steps("losses/qf_loss"));
    let episodes = steps("charts/episodic_return");
    assert!(
        episodes.iter().any(|&s| s > 800 && s <= 1000),
        "{episodes:?}"
    );
    assert_eq!(steps("charts/episodic_length"), episodes);
}

#[test]
fn our_writer_frames_the_decoded_events_into_the_same_bytes() {
    let (tb, _) = fixture();
    for path in event_files(&tb).unwrap() {
        let bytes = std::fs::read(&path).unwrap();
        let again: Vec<u8> = read_events(&path)
            .unwrap()
            .iter()
            .flat_map(|e| frame(&e.encode()))
            .collect();
        assert_eq!(again, bytes, "{}", path.display());
    }
}

//! The DST fuzz corpus (`fuzz/corpus/dst_reader/`) replayed as ordinary
//! tests, so `cargo test` covers what `cargo fuzz run dst_reader` starts
//! from (and any crash input saved in `fuzz/artifacts/dst_reader/`).

use crate::support::root;
use anistitch::export::dst;

#[test]
fn fuzz_corpus_replays_without_panics_and_with_the_expected_verdicts() {
    let mut seen = 0;
    for dir in ["fuzz/corpus/dst_reader", "fuzz/artifacts/dst_reader"] {
        let Ok(entries) = std::fs::read_dir(root().join(dir)) else {
            continue;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            let bytes = std::fs::read(&path).unwrap();
            dst::fuzz_check(&bytes);
            seen += 1;
            // Seed files say by name whether they are broken.
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            let broken = ["truncated", "no-end", "garbage", "bad-record", "short"]
                .iter()
                .any(|b| name.starts_with(b));
            if dir.ends_with("corpus/dst_reader") && !name.starts_with("fuzz-") {
                assert_eq!(
                    dst::read(&bytes).is_err(),
                    broken,
                    "{name}: {:?}",
                    dst::read(&bytes).err()
                );
            }
        }
    }
    assert!(seen >= 14, "the seed corpus is there ({seen} files)");
}

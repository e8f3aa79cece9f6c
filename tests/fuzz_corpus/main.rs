//! Replays the fuzz corpora (`fuzz/corpus/<target>/`, the crash inputs that were fixed among
//! them) through the fuzz targets' own bodies (`fuzz/src/lib.rs`) on the stable toolchain:
//! every input must be handled without a panic. `cargo +nightly fuzz run <target>` grows the
//! corpora; this suite keeps what they found fixed.

#[path = "../../fuzz/src/lib.rs"]
#[allow(dead_code)]
mod bodies;

use std::path::{Path, PathBuf};

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus").join(target)
}

fn inputs(target: &str) -> Vec<PathBuf> {
    let dir = corpus_dir(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("corpus {}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_target_has_a_corpus() {
    for (name, _) in bodies::TARGETS {
        assert!(!inputs(name).is_empty(), "fuzz/corpus/{name}/ is empty");
    }
    let targets = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/fuzz_targets");
    let mut on_disk: Vec<String> = std::fs::read_dir(&targets)
        .expect("fuzz/fuzz_targets")
        .map(|e| e.expect("entry").path().file_stem().expect("name").to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = bodies::TARGETS.iter().map(|(n, _)| n.to_string()).collect();
    listed.sort();
    assert_eq!(on_disk, listed, "every fuzz target is replayed, and only those");
}

#[test]
fn corpora_replay_without_panics() {
    let mut failures = Vec::new();
    let mut total = 0;
    for (name, body) in bodies::TARGETS {
        for path in inputs(name) {
            let data = std::fs::read(&path).expect("corpus file");
            total += 1;
            if std::panic::catch_unwind(|| body(&data)).is_err() {
                failures.push(path.display().to_string());
            }
        }
    }
    assert!(failures.is_empty(), "{} of {total} corpus inputs panicked:\n{}", failures.len(), failures.join("\n"));
}

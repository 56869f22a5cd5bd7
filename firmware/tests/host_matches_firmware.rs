//! Issue 20: the firmware's generated start states equal the host's bit for bit.
//!
//! The firmware (`src/main.rs`, built for `thumbv7em-none-eabihf` and run under QEMU's
//! `mps2-an386`) prints a transcript of everything it computed: the buffers' digests, every
//! generated state's `f32` bits in hex, each generation report, and the typed errors for the
//! corrupted blobs. This test runs the same library code (`gene_firmware::run`: the same
//! fixture, blobs, settings and seeds) through gene-core on the host and requires the
//! firmware's transcript, less its `measure:` lines (instruction counts and stack use, which
//! the host does not have), to equal the host's byte for byte.
//!
//! The firmware transcript is read from `$GENE_FIRMWARE_TRANSCRIPT` when set (`.ci/firmware.sh`
//! sets it to the output of the QEMU run it just did), else from the committed
//! `fixtures/qemu-transcript.txt` (re-mint: see README, "Firmware").

use std::path::PathBuf;

use gene_firmware::{CASES, Storage, T, TRANSCRIPT_END, TRANSCRIPT_HEADER, run};

fn firmware_transcript() -> (PathBuf, String) {
    let path = std::env::var_os("GENE_FIRMWARE_TRANSCRIPT").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/qemu-transcript.txt"),
        PathBuf::from,
    );
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading the firmware transcript {}: {e}", path.display()));
    (path, text)
}

fn host_transcript() -> String {
    let mut storage = Box::new(Storage::new());
    let mut out = String::new();
    if let Err(e) = run(&mut storage, &mut out, &mut || 0, &mut |_| {}) {
        panic!("the host run failed: {e}\ntranscript so far:\n{out}");
    }
    out
}

#[test]
fn firmware_transcript_equals_the_hosts_bit_for_bit() {
    let (path, firmware) = firmware_transcript();
    let firmware: Vec<&str> = firmware
        .lines()
        .filter(|l| !l.starts_with("measure:"))
        .collect();
    let host = host_transcript();
    let host: Vec<&str> = host.lines().collect();
    assert_eq!(host.first(), Some(&TRANSCRIPT_HEADER));
    assert_eq!(host.last(), Some(&TRANSCRIPT_END));
    // Every case printed all T states: the comparison below covers them all.
    let starts = host.iter().filter(|l| l.starts_with("  start ")).count();
    assert_eq!(starts, CASES.len() * T);
    for (i, (h, f)) in host.iter().zip(&firmware).enumerate() {
        assert_eq!(
            h,
            f,
            "line {} differs between the host (left) and the firmware transcript {} (right)",
            i + 1,
            path.display()
        );
    }
    assert_eq!(
        host.len(),
        firmware.len(),
        "the firmware transcript {} has {} lines (without measure:), the host's {}",
        path.display(),
        firmware.len(),
        host.len()
    );
}

#[test]
fn firmware_refused_every_bad_blob_with_a_typed_error() {
    let (_, firmware) = firmware_transcript();
    for error in ["ChecksumMismatch", "TruncatedModel", "ModelShapeMismatch"] {
        assert!(
            firmware
                .lines()
                .any(|l| l.starts_with("refused ") && l.contains(&format!(": {error}"))),
            "no refusal with {error} in the firmware transcript"
        );
    }
    assert!(firmware.lines().all(|l| !l.starts_with("error:")));
}

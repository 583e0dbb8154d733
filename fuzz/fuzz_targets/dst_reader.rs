//! Fuzz target: the DST reader never panics, and what it accepts is
//! consistent (see `anistitch::export::dst::fuzz_check`). The corpus in
//! `fuzz/corpus/dst_reader/` is replayed by `cargo test` (tests/it/export_fuzz.rs).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    anistitch::export::dst::fuzz_check(data);
});

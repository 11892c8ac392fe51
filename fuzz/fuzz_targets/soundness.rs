//! The differential soundness test with seeds from the fuzzer: a generated program the checker
//! finds clean must run in the exact simulated lab without breaking a promise the checker makes.
#![no_main]

use labflow_runtime::soundness::{self, Verdict};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut bytes = [0u8; 8];
    for (slot, byte) in bytes.iter_mut().zip(data) {
        *slot = *byte;
    }
    let seed = u64::from_le_bytes(bytes);
    if let (program, Verdict::Unsound(why)) = soundness::case(seed) {
        panic!("seed {seed}: {why}\n{}", program.source);
    }
});

//! Serde-encoded control messages (status, evaluation, acknowledgements): any bytes either
//! decode to a message whose encoding decodes and encodes to the same bytes, or are
//! rejected (bincode's varints allow several encodings of one number, so the input bytes
//! themselves need not come back).
#![no_main]

use libfuzzer_sys::fuzz_target;
use wire::{decode_control, encode_control};

fuzz_target!(|data: &[u8]| {
    if let Ok(message) = decode_control(data) {
        // Compared as bytes: statuses legitimately carry NaN (e.g. RIS-only losses under SAC).
        let again = encode_control(&message);
        let decoded = decode_control(&again).expect("a re-encoded message decodes");
        assert_eq!(encode_control(&decoded), again);
    }
});

//! Checkpoint files (safetensors + content checksum): truncated, bit-flipped or forged
//! bytes are refused with an error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(tensors) = nets::Tensors::from_bytes(data, "fuzz input") {
        for name in tensors.names().map(str::to_string).collect::<Vec<_>>() {
            let _ = tensors.scalar(&name);
        }
        let integers: Vec<String> = tensors.iter_u64().map(|(n, _, _)| n.to_string()).collect();
        for name in integers {
            for width in 1..=4 {
                let _ = tensors.u64_rows(&name, width);
            }
        }
    }
});

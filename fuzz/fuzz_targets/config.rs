//! Experiment configs: any text is either a valid config (which survives a round trip
//! through `to_toml`) or an error naming what is wrong; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use config::ExperimentConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = ExperimentConfig::from_toml(text) {
        let written = config.to_toml();
        let again = ExperimentConfig::from_toml(&written).expect("a written config parses");
        // Compared as written text: what a role reads back is exactly what was written.
        assert_eq!(again.to_toml(), written);
    }
});

//! Certificate JSON: any text gives a certificate or an error. Checking a parsed certificate
//! recomputes the proof, so only small inputs are checked (libFuzzer's -max_len keeps them so).
#![no_main]
use libfuzzer_sys::fuzz_target;
use marvel::verify::certificate::Certificate;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(c) = serde_json::from_str::<Certificate>(text) {
            let _ = c.check();
        }
    }
});

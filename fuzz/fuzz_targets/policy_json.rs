//! Policy JSON: any text gives a checked policy (which serializes again) or an error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(p) = marvel::policy::Policy::from_json_str(text, "fuzz.json") {
            let _ = p.to_json_string();
        }
    }
});

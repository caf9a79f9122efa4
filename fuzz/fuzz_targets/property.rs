//! The property syntax (`s0`, `safe`, `reach`): any text gives a property or an error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let vars: Vec<String> = ["x", "v", "theta", "omega"].map(String::from).to_vec();
        if let Ok(p) = marvel::spec::parse_property(text, &vars) {
            let _ = p.holds(&[0.0, 0.5, -1.0, 2.0]);
            let _ = p.as_box(vars.len());
        }
    }
});

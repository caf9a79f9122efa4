//! The benchmark reader: any text is a known-dynamics benchmark, a MuJoCo task or an error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = marvel::benchmark::Benchmark::parse(text, "fuzz.toml");
        let _ = marvel::benchmark::mujoco::MujocoBenchmark::parse(text, "fuzz.toml");
    }
});

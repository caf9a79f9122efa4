//! MJCF loading: any text compiles to a model or gives the loader's error, through MuJoCo's
//! virtual file system (nothing is read from disk).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = marvel::sim::model::Model::load_from_str("fuzz.xml", text);
    }
});

//! The dynamics expression syntax: any text gives a DAG or an error; a DAG steps concretely.
#![no_main]
use libfuzzer_sys::fuzz_target;
use marvel::dynamics::Dynamics;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let vars: Vec<String> = ["x", "v"].map(String::from).to_vec();
        let actions = vec!["u".to_string()];
        let constants = vec![("dt".to_string(), 0.02), ("g".to_string(), 9.81)];
        if let Ok(d) = marvel::dynamics::parse_dynamics(text, &vars, &actions, &constants) {
            let mut next = [0.0; 2];
            d.step(&[0.1, -0.2], &[0.5], &mut next);
        }
    }
});

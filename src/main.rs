fn main() {
    println!("marvel {}", env!("CARGO_PKG_VERSION"));
}

//! The `orchesis` binary: parses configuration and runs one mode.
fn main() {
    println!("orchesis");
}

//! `sqlx::migrate!` embeds the migration files at compile time; without this, adding a
//! migration would not rebuild the crate (cargo only tracks the Rust sources).
fn main() {
    println!("cargo:rerun-if-changed=../../migrations");
}

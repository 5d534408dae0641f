//! Rebuilds the server when a migration is added: `sqlx::migrate!` embeds `migrations/` at
//! compile time, and cargo does not watch that directory by itself.

fn main() {
    println!("cargo:rerun-if-changed=../migrations");
}

//! Rebuilds the coordinator when a migration is added or changed: `sqlx::migrate!` embeds
//! `migrations/` at compile time, and cargo does not otherwise know the folder is an input.
fn main() {
    println!("cargo:rerun-if-changed=../migrations");
}

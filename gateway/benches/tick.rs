// Placeholder so the workspace loads; the gateway engineer replaces it with the criterion bench.
fn main() {}

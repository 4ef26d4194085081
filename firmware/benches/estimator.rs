// Placeholder so the workspace manifest parses; the estimator benchmark replaces it.
fn main() {}

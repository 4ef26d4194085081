//! Cross-crate tests of slung live in `tests/tests/`; this library holds their shared fixtures.

use std::path::PathBuf;

/// The shared reference data folder (`../shared/data` beside the checkout).
pub fn shared_data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data")
}

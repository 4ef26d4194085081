//! Where the PX4 SITL runtime comes from: `--px4 DIR` (a folder holding `bin/px4` and `etc/`, as
//! `../shared/px4/build.sh` writes it), or by default the prebuilt runtime in `../shared/px4`
//! beside the checkout, unpacked into a temporary folder for the run.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

/// The prebuilt runtime's archive, in the shared folder.
pub const ARCHIVE: &str = "px4-v1.15.4-sitl-bin.tgz";

/// A PX4 SITL runtime ready to start.
pub struct Px4Runtime {
    dir: PathBuf,
    /// The unpacked archive, removed when the runtime is dropped.
    _unpacked: Option<tempfile::TempDir>,
}

impl Px4Runtime {
    /// `dir` if given, else the shared prebuilt runtime unpacked.
    pub fn resolve(dir: Option<&Path>) -> anyhow::Result<Self> {
        match dir {
            Some(dir) => {
                check_runtime(dir)?;
                Ok(Self {
                    dir: dir.to_path_buf(),
                    _unpacked: None,
                })
            }
            None => Self::unpack(&shared_px4_dir()),
        }
    }

    /// Unpacks `shared/px4-v1.15.4-sitl-bin.tgz`.
    pub fn unpack(shared: &Path) -> anyhow::Result<Self> {
        let archive = shared.join(ARCHIVE);
        if !archive.is_file() {
            bail!(
                "no PX4 runtime: {} is missing. The prebuilt PX4 v1.15.4 SITL runtime lives in ../shared/px4 \
                 beside the checkout; rebuild it with ../shared/px4/build.sh OUT_DIR and pass --px4 OUT_DIR",
                archive.display()
            );
        }
        let tmp = tempfile::Builder::new()
            .prefix("slung-px4-")
            .tempdir()
            .context("creating a folder for the PX4 runtime")?;
        let status = std::process::Command::new("tar")
            .arg("xzf")
            .arg(&archive)
            .arg("-C")
            .arg(tmp.path())
            .status()
            .context("running tar to unpack the PX4 runtime")?;
        if !status.success() {
            bail!("unpacking {} failed ({status})", archive.display());
        }
        check_runtime(tmp.path())?;
        Ok(Self {
            dir: tmp.path().to_path_buf(),
            _unpacked: Some(tmp),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn px4_binary(&self) -> PathBuf {
        self.dir.join("bin/px4")
    }

    pub fn etc(&self) -> PathBuf {
        self.dir.join("etc")
    }
}

fn check_runtime(dir: &Path) -> anyhow::Result<()> {
    for need in ["bin/px4", "etc/init.d-posix/rcS"] {
        if !dir.join(need).is_file() {
            bail!(
                "{} is not a PX4 SITL runtime: it has no {need} (build one with ../shared/px4/build.sh OUT_DIR, \
                 or leave --px4 out to use the prebuilt one in ../shared/px4)",
                dir.display()
            );
        }
    }
    Ok(())
}

/// `../shared/px4` beside the checkout this executable was built from, or beside the current
/// folder's checkout.
pub fn shared_px4_dir() -> PathBuf {
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/px4");
    if built.is_dir() {
        return built;
    }
    PathBuf::from("../shared/px4")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_runtime_names_the_shared_folder_and_build_script() {
        let empty = tempfile::tempdir().unwrap();
        let e = Px4Runtime::unpack(empty.path()).err().unwrap().to_string();
        assert!(e.contains("../shared/px4") && e.contains("build.sh"), "{e}");
        let e = Px4Runtime::resolve(Some(empty.path())).err().unwrap().to_string();
        assert!(e.contains("bin/px4") && e.contains("build.sh"), "{e}");
    }

    #[test]
    fn the_shared_runtime_unpacks() {
        let rt = Px4Runtime::resolve(None).unwrap();
        assert!(rt.px4_binary().is_file());
        assert!(rt.etc().join("init.d-posix/airframes/10016_none_iris").is_file());
    }
}

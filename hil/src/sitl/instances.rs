//! PX4 SITL processes: one per drone, each in a fresh working folder (PX4 keeps its parameters,
//! dataman and logs there), booted as the airframe that makes PX4 fly the world's drone, and
//! stopped however the harness ends: on drop, and by the kernel if the harness dies
//! (`PR_SET_PDEATHSIG`).

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use slung_host_sim::sitl::airframe::{self, Param};

use super::runtime::Px4Runtime;

/// One running PX4.
pub struct Px4Instance {
    /// PX4's `-i`: ports 4560 + i (simulator), 14540 + i (offboard link), MAV_SYS_ID i + 1.
    pub instance: u16,
    pub work_dir: PathBuf,
    /// PX4's console output.
    pub console: PathBuf,
    child: Child,
    pub exit: Option<std::process::ExitStatus>,
}

impl Px4Instance {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn running(&mut self) -> bool {
        crate::process::still_running(&mut self.child, &mut self.exit)
    }

    fn interrupt(&mut self) {
        if self.running()
            && let Ok(pid) = i32::try_from(self.pid())
        {
            let _ = kill(Pid::from_raw(pid), Signal::SIGINT);
        }
    }

    fn kill_now(&mut self) {
        if self.running() {
            // SIGKILL to its process group: PX4's threads outlive a main thread that has exited.
            if let Ok(pid) = i32::try_from(self.pid()) {
                let _ = nix::sys::signal::killpg(Pid::from_raw(pid), Signal::SIGKILL);
            }
            let _ = self.child.kill();
            self.exit = self.child.wait().ok();
        }
    }

    /// PX4's flight logs (`log/<date>/*.ulg` under its working folder), oldest first.
    pub fn flight_logs(&self) -> Vec<PathBuf> {
        let mut logs = Vec::new();
        if let Ok(days) = std::fs::read_dir(self.work_dir.join("log")) {
            for day in days.flatten() {
                if let Ok(files) = std::fs::read_dir(day.path()) {
                    logs.extend(
                        files
                            .flatten()
                            .map(|f| f.path())
                            .filter(|p| p.extension().is_some_and(|e| e == "ulg")),
                    );
                }
            }
        }
        logs.sort();
        logs
    }

    /// utime + stime so far, s (None once it has exited).
    pub fn cpu_s(&self) -> Option<f64> {
        crate::process::proc_cpu_s(self.pid())
    }
}

impl Drop for Px4Instance {
    fn drop(&mut self) {
        // Dropped without a simulator stepping it, PX4 in lockstep cannot shut down: kill it.
        self.kill_now();
    }
}

/// SIGINT to every instance (PX4 shuts down and closes its log), then SIGKILL to those still
/// running after `grace`. In lockstep PX4 shuts down on its simulated clock: keep the simulator
/// stepping meanwhile.
pub fn stop_all(instances: &mut [Px4Instance], grace: Duration) {
    for i in instances.iter_mut() {
        i.interrupt();
    }
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline && instances.iter_mut().any(|i| i.running()) {
        std::thread::sleep(Duration::from_millis(20));
    }
    for i in instances.iter_mut() {
        i.kill_now();
    }
}

/// Starts PX4 instances `first..first + count` from `runtime`, working folders under `work`,
/// with `params` as their airframe defaults.
pub fn start(
    runtime: &Px4Runtime,
    first: u16,
    count: u16,
    params: &[Param],
    work: &Path,
) -> anyhow::Result<Vec<Px4Instance>> {
    let hook = work.join("rc");
    std::fs::create_dir_all(&hook).with_context(|| format!("creating {}", hook.display()))?;
    let script = hook.join("px4-rc.params");
    std::fs::write(&script, airframe::rc_params_script(params))
        .with_context(|| format!("writing {}", script.display()))?;
    // rcS sources `px4-rc.params` through PATH, its own folder last: ours is found first.
    let path = match std::env::var_os("PATH") {
        Some(p) => {
            let mut dirs = vec![hook.clone()];
            dirs.extend(std::env::split_paths(&p));
            std::env::join_paths(dirs).context("PATH")?
        }
        None => hook.clone().into_os_string(),
    };
    let mut out = Vec::new();
    for instance in first..first + count {
        let work_dir = work.join(instance.to_string());
        std::fs::create_dir_all(&work_dir).with_context(|| format!("creating {}", work_dir.display()))?;
        let console = work.join(format!("px4-{instance}.log"));
        let log = File::create(&console).with_context(|| format!("creating {}", console.display()))?;
        let err = log.try_clone().context("PX4 console log")?;
        let mut cmd = Command::new(runtime.px4_binary());
        cmd.arg("-i")
            .arg(instance.to_string())
            .arg("-d")
            .arg(runtime.etc())
            .current_dir(&work_dir)
            .env("PATH", &path)
            .env("PX4_SYS_AUTOSTART", airframe::AUTOSTART.to_string())
            .env("PX4_SIM_MODEL", airframe::SIM_MODEL)
            // These select another simulator or rescale PX4's failsafe times.
            .env_remove("PX4_SIMULATOR")
            .env_remove("PX4_SIM_SPEED_FACTOR")
            .env_remove("PX4_SIM_HOSTNAME")
            .env_remove("PX4_SIM_HOST_ADDR")
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(err)
            // Its own process group: a terminal's Ctrl-C reaches the harness, which stops PX4.
            .process_group(0);
        // SAFETY: prctl is async-signal-safe and touches only the child's own state.
        unsafe {
            cmd.pre_exec(|| {
                nix::sys::prctl::set_pdeathsig(Signal::SIGKILL).map_err(std::io::Error::from)?;
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {} -i {instance}", runtime.px4_binary().display()))?;
        out.push(Px4Instance {
            instance,
            work_dir,
            console,
            child,
            exit: None,
        });
    }
    Ok(out)
}

//! Deployment checks that need no cross toolchain: the example configs pass slungd's own validation,
//! `systemd-analyze` has nothing to say about the unit, the unit keeps its hardening, and the .deb
//! metadata ships what the unit and the README expect. scripts/check-pi.sh repeats the config and
//! unit checks with the aarch64 binary under qemu.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

use slung_firmware::daemon::DaemonConfig;
use slung_firmware::daemon::config::LogTarget;
use slung_tests::workspace_root;

const UNIT_FILE: &str = "slungd@.service";
/// The instance the unit checks run on; any drone's name would do.
const UNIT_INSTANCE: &str = "slungd@drone1.service";
/// Highest `systemd-analyze security` exposure accepted (0 = locked down, 10 = unprotected).
const MAX_EXPOSURE: f64 = 2.0;

fn deploy_dir() -> PathBuf {
    workspace_root().join("firmware/deploy")
}

fn example_configs() -> Vec<PathBuf> {
    let dir = deploy_dir().join("config");
    let mut configs: Vec<PathBuf> = fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| entry.expect("a readable directory entry").path())
        .filter(|path| path.extension().is_some_and(|ext| ext == "toml"))
        .collect();
    configs.sort();
    configs
}

fn load(path: &Path) -> DaemonConfig {
    DaemonConfig::from_file(path).unwrap_or_else(|e| panic!("{e}"))
}

/// The unit's `[Service]`-style settings: key to every value it is given, in order.
fn unit_settings() -> BTreeMap<String, Vec<String>> {
    let path = deploy_dir().join(UNIT_FILE);
    let text = fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut settings: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with('#') || line.starts_with('[') || line.is_empty() {
            continue;
        }
        let (key, value) = line
            .split_once('=')
            .unwrap_or_else(|| panic!("{UNIT_FILE}: not a key=value line: {line}"));
        settings
            .entry(key.trim().to_string())
            .or_default()
            .push(value.trim().to_string());
    }
    settings
}

/// The one value of `key`, which must be set exactly once.
fn single<'a>(settings: &'a BTreeMap<String, Vec<String>>, key: &str) -> &'a str {
    match settings.get(key).map(Vec::as_slice) {
        Some([value]) => value,
        other => panic!("{UNIT_FILE}: {key}= must be set once, found {other:?}"),
    }
}

/// Every word given to a list-valued key, over all its lines.
fn words(settings: &BTreeMap<String, Vec<String>>, key: &str) -> BTreeSet<String> {
    settings
        .get(key)
        .into_iter()
        .flatten()
        .flat_map(|value| value.split_whitespace().map(str::to_string))
        .collect()
}

/// A systemd time span as seconds (`90s`, `5s`, `2min`, or bare seconds).
fn seconds(span: &str) -> f64 {
    let (number, scale) = if let Some(n) = span.strip_suffix("min") {
        (n, 60.0)
    } else if let Some(n) = span.strip_suffix('s') {
        (n, 1.0)
    } else {
        (span, 1.0)
    };
    number
        .trim()
        .parse::<f64>()
        .unwrap_or_else(|e| panic!("time span {span:?}: {e}"))
        * scale
}

/// Whether `tool` runs; absent, the test skips with a message, except under CI where it must be there.
fn tool_present(tool: &str) -> bool {
    let present = Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !present {
        assert!(
            std::env::var_os("CI").is_none(),
            "{tool} is not installed; CI needs it for the deployment checks"
        );
        eprintln!("skipped: {tool} is not installed");
    }
    present
}

/// A throwaway root for `systemd-analyze --root`: the unit, an executable at `/usr/bin/slungd`, the
/// example configs in `/etc/slungd`, and the host's system units (it resolves sysinit.target there).
struct UnitRoot(PathBuf);

impl UnitRoot {
    fn new() -> Self {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        let root = std::env::temp_dir().join(format!(
            "slung-deploy-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        for dir in ["etc/systemd/system", "etc/slungd", "usr/bin", "usr/lib/systemd/system"] {
            fs::create_dir_all(root.join(dir)).expect("the temporary directory is writable");
        }
        fs::copy(
            deploy_dir().join(UNIT_FILE),
            root.join("etc/systemd/system").join(UNIT_FILE),
        )
        .expect("the unit file copies");
        for config in example_configs() {
            let name = config.file_name().expect("a config file has a name");
            fs::copy(&config, root.join("etc/slungd").join(name)).expect("the example config copies");
        }
        // systemd-analyze only checks that ExecStart= names an executable.
        let slungd = root.join("usr/bin/slungd");
        fs::write(&slungd, "#!/bin/sh\nexit 0\n").expect("the stub binary writes");
        fs::set_permissions(&slungd, fs::Permissions::from_mode(0o755)).expect("the stub binary is made executable");
        let host_units = Path::new("/usr/lib/systemd/system");
        for entry in fs::read_dir(host_units).unwrap_or_else(|e| panic!("{}: {e}", host_units.display())) {
            let entry = entry.expect("a readable directory entry");
            // Unit files only; the .wants/ folders and links do not matter to the checks.
            if entry.file_type().is_ok_and(|t| t.is_file()) {
                let target = root.join("usr/lib/systemd/system").join(entry.file_name());
                fs::copy(entry.path(), target).expect("a host unit copies");
            }
        }
        Self(root)
    }

    fn analyze(&self, args: &[&str]) -> Output {
        Command::new("systemd-analyze")
            .args(args)
            .arg(format!("--root={}", self.0.display()))
            .arg(UNIT_INSTANCE)
            .output()
            .expect("systemd-analyze runs")
    }
}

impl Drop for UnitRoot {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

#[test]
fn every_example_config_passes_slungd_validation() {
    let configs = example_configs();
    let names: Vec<_> = configs.iter().filter_map(|p| p.file_stem()?.to_str()).collect();
    assert_eq!(names, ["drone1", "drone2", "drone3"]);
    for (path, expected_id) in configs.iter().zip(1u8..) {
        let config = load(path);
        assert_eq!(config.core.drone_id, expected_id, "{}", path.display());
        assert_eq!(config.core.drones, 3, "{}", path.display());
    }
}

#[test]
fn each_drone_connects_to_every_other_drone_and_not_itself() {
    let configs: Vec<DaemonConfig> = example_configs().iter().map(|p| load(p)).collect();
    let addresses: Vec<BTreeSet<String>> = configs
        .iter()
        .map(|c| c.bus.connect.iter().cloned().collect())
        .collect();
    for (i, config) in configs.iter().enumerate() {
        assert_eq!(config.bus.connect.len(), configs.len() - 1, "drone {}", i + 1);
        assert_eq!(
            addresses[i].len(),
            config.bus.connect.len(),
            "drone {} repeats a peer",
            i + 1
        );
    }
    // Every endpoint is named by exactly the drones other than its owner: n - 1 of the n configs.
    let all: BTreeSet<&String> = addresses.iter().flatten().collect();
    assert_eq!(all.len(), configs.len(), "one endpoint per drone: {all:?}");
    for endpoint in all {
        let named_by = addresses.iter().filter(|set| set.contains(endpoint)).count();
        assert_eq!(named_by, configs.len() - 1, "{endpoint}");
    }
}

#[test]
fn example_configs_differ_only_in_identity_origin_and_peers() {
    let mut configs: Vec<DaemonConfig> = example_configs().iter().map(|p| load(p)).collect();
    let origins: BTreeSet<String> = configs
        .iter()
        .map(|c| format!("{:?}", c.core.mission.local_origin_ned_m))
        .collect();
    assert_eq!(origins.len(), configs.len(), "each drone starts at its own slot");
    for config in &mut configs {
        config.core.drone_id = 1;
        config.core.mission.local_origin_ned_m = [0.0; 3];
        config.bus.connect.clear();
    }
    for config in &configs[1..] {
        assert_eq!(config, &configs[0]);
    }
}

#[test]
fn example_log_dirs_are_writable_inside_the_sandbox() {
    // ProtectSystem=strict leaves only the unit's StateDirectory= (under /var/lib) writable.
    let state_dirs: Vec<PathBuf> = words(&unit_settings(), "StateDirectory")
        .iter()
        .map(|d| Path::new("/var/lib").join(d))
        .collect();
    assert!(!state_dirs.is_empty(), "the unit has no StateDirectory=");
    for path in example_configs() {
        let config = load(&path);
        assert!(
            state_dirs.iter().any(|dir| config.log.dir.starts_with(dir)),
            "{}: log.dir {} is outside the unit's StateDirectory {state_dirs:?}",
            path.display(),
            config.log.dir.display()
        );
        assert_eq!(
            config.logging.target,
            LogTarget::Journald,
            "{}: a service logs to journald",
            path.display()
        );
    }
}

#[test]
fn stop_timeout_outlasts_the_airborne_shutdown_policy() {
    let settings = unit_settings();
    assert_eq!(single(&settings, "KillSignal"), "SIGTERM");
    let stop_s = seconds(single(&settings, "TimeoutStopSec"));
    for path in example_configs() {
        let policy_s = load(&path).shutdown.timeout_s;
        // Ten seconds for the daemon to close its log and exit after the landing policy times out.
        assert!(
            stop_s >= policy_s + 10.0,
            "TimeoutStopSec={stop_s} s does not outlast {}: shutdown.timeout_s = {policy_s} s",
            path.display()
        );
    }
}

#[test]
fn unit_keeps_its_hardening() {
    let settings = unit_settings();
    for (key, value) in [
        ("Type", "notify"),
        ("Restart", "on-failure"),
        ("User", "slungd"),
        ("ProtectSystem", "strict"),
        ("ProtectHome", "yes"),
        ("NoNewPrivileges", "yes"),
        ("CapabilityBoundingSet", ""),
        ("MemoryDenyWriteExecute", "yes"),
        ("LockPersonality", "yes"),
        ("ProtectKernelTunables", "yes"),
        ("ProtectKernelModules", "yes"),
        ("ProtectKernelLogs", "yes"),
        ("ProtectControlGroups", "yes"),
        ("RestrictNamespaces", "yes"),
        ("RestrictSUIDSGID", "yes"),
        ("SystemCallArchitectures", "native"),
        ("ExecStart", "/usr/bin/slungd --config /etc/slungd/%i.toml"),
    ] {
        assert_eq!(single(&settings, key), value, "{key}=");
    }
    assert!(seconds(single(&settings, "WatchdogSec")) > 0.0);
    assert!(words(&settings, "SupplementaryGroups").contains("dialout"));
    assert!(words(&settings, "SystemCallFilter").contains("@system-service"));
    let families: BTreeSet<String> = words(&settings, "RestrictAddressFamilies");
    let wanted: BTreeSet<String> = ["AF_INET", "AF_INET6", "AF_UNIX", "AF_NETLINK"]
        .map(String::from)
        .into();
    assert_eq!(families, wanted);
    // PrivateDevices= would hide the UART; DynamicUser= cannot own persistent logs or join dialout.
    for absent in ["PrivateDevices", "DynamicUser"] {
        assert!(!settings.contains_key(absent), "{absent}= must not be set");
    }
    // The serial device classes the autopilot may sit on stay reachable under DevicePolicy=closed.
    let devices = words(&settings, "DeviceAllow");
    for class in ["char-ttyAMA", "char-ttyS", "char-ttyACM", "char-ttyUSB"] {
        assert!(devices.contains(class), "DeviceAllow= lacks {class}");
    }
}

#[test]
fn systemd_analyze_verify_has_nothing_to_say_about_the_unit() {
    if !tool_present("systemd-analyze") {
        return;
    }
    let root = UnitRoot::new();
    let output = root.analyze(&["verify"]);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    // verify exits 0 on warnings, so its output is the verdict.
    assert!(output.status.success(), "systemd-analyze verify failed:\n{said}");
    let about_us: Vec<&str> = said.lines().filter(|line| line.contains("slungd")).collect();
    assert!(
        about_us.is_empty(),
        "systemd-analyze verify warns:\n{}",
        about_us.join("\n")
    );
}

#[test]
fn systemd_analyze_verify_reports_a_broken_unit() {
    // The check above is only worth something if verify speaks up about a bad key in our unit.
    if !tool_present("systemd-analyze") {
        return;
    }
    let root = UnitRoot::new();
    let unit = root.0.join("etc/systemd/system").join(UNIT_FILE);
    let text = fs::read_to_string(&unit).expect("the copied unit reads");
    fs::write(&unit, text.replace("ProtectHome=yes", "ProtectHome=maybe")).expect("the copied unit writes");
    let output = root.analyze(&["verify"]);
    let said = String::from_utf8_lossy(&output.stderr);
    assert!(
        said.lines()
            .any(|line| line.contains(UNIT_FILE) && line.contains("maybe")),
        "no warning about ProtectHome=maybe in:\n{said}"
    );
}

#[test]
fn systemd_analyze_security_exposure_is_low() {
    if !tool_present("systemd-analyze") {
        return;
    }
    let root = UnitRoot::new();
    let output = root.analyze(&["security", "--offline=true", "--no-pager"]);
    let report = String::from_utf8_lossy(&output.stdout);
    let overall = report
        .lines()
        .find(|line| line.contains("Overall exposure level"))
        .unwrap_or_else(|| {
            panic!(
                "no overall exposure in:\n{report}{}",
                String::from_utf8_lossy(&output.stderr)
            )
        });
    eprintln!("{overall}");
    let exposure: f64 = overall
        .split(':')
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|number| number.parse().ok())
        .unwrap_or_else(|| panic!("cannot read the exposure in {overall:?}"));
    assert!(exposure <= MAX_EXPOSURE, "{overall}");
}

#[test]
fn sysusers_creates_slungd_in_dialout() {
    if !tool_present("systemd-sysusers") {
        return;
    }
    let root = UnitRoot::new();
    let etc = root.0.join("etc");
    // The host's dialout group (gid 20 on Debian) as a Pi's /etc/group has it.
    fs::write(etc.join("group"), "root:x:0:\ndialout:x:20:\n").expect("group writes");
    fs::write(etc.join("passwd"), "root:x:0:0:root:/root:/bin/bash\n").expect("passwd writes");
    let output = Command::new("systemd-sysusers")
        .arg(format!("--root={}", root.0.display()))
        .arg(deploy_dir().join("slungd.sysusers"))
        .output()
        .expect("systemd-sysusers runs");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let passwd = fs::read_to_string(etc.join("passwd")).expect("passwd reads");
    let group = fs::read_to_string(etc.join("group")).expect("group reads");
    let user = passwd
        .lines()
        .find(|l| l.starts_with("slungd:"))
        .unwrap_or_else(|| panic!("no slungd in\n{passwd}"));
    assert!(user.ends_with(":/usr/sbin/nologin"), "{user}");
    let uid: u32 = user
        .split(':')
        .nth(2)
        .and_then(|u| u.parse().ok())
        .expect("a numeric uid");
    assert!((1..1000).contains(&uid), "a system user: {user}");
    let dialout = group
        .lines()
        .find(|l| l.starts_with("dialout:"))
        .expect("dialout is kept");
    assert!(
        dialout
            .rsplit(':')
            .next()
            .is_some_and(|members| members.split(',').any(|m| m == "slungd")),
        "{dialout}"
    );
}

#[test]
fn maintainer_scripts_are_valid_shell() {
    for script in ["postinst", "prerm", "postrm"] {
        let path = deploy_dir().join("debian").join(script);
        let output = Command::new("sh").arg("-n").arg(&path).output().expect("sh runs");
        assert!(
            output.status.success(),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&output.stderr)
        );
    }
}

#[test]
fn deb_ships_the_binary_unit_sysusers_and_every_example_config() {
    let manifest_path = workspace_root().join("firmware/Cargo.toml");
    let manifest: toml::Table = fs::read_to_string(&manifest_path)
        .expect("firmware/Cargo.toml reads")
        .parse()
        .unwrap_or_else(|e| panic!("{}: {e}", manifest_path.display()));
    let deb = &manifest["package"]["metadata"]["deb"];
    let assets: Vec<(String, String)> = deb["assets"]
        .as_array()
        .expect("assets is a list")
        .iter()
        .map(|asset| {
            let asset = asset.as_array().expect("an asset is [source, destination, mode]");
            (
                asset[0].as_str().expect("source").to_string(),
                asset[1].as_str().expect("destination").to_string(),
            )
        })
        .collect();
    let firmware = workspace_root().join("firmware");
    for (source, _) in &assets {
        // The binary comes from the build; everything else is a file in the repository.
        assert!(
            source.starts_with("target/") || firmware.join(source).is_file(),
            "asset {source} is missing"
        );
    }
    let installs = |source: &str, destination: &str| assets.iter().any(|(s, d)| s == source && d == destination);
    assert!(installs("target/release/slungd", "usr/bin/"));
    assert!(installs(&format!("deploy/{UNIT_FILE}"), "usr/lib/systemd/system/"));
    assert!(installs("deploy/slungd.sysusers", "usr/lib/sysusers.d/slungd.conf"));
    let conf_files: BTreeSet<&str> = deb["conf-files"]
        .as_array()
        .expect("conf-files is a list")
        .iter()
        .filter_map(|f| f.as_str())
        .collect();
    let dir = deploy_dir().join("config");
    for entry in fs::read_dir(&dir).expect("the config folder reads") {
        let name = entry
            .expect("a readable directory entry")
            .file_name()
            .into_string()
            .expect("UTF-8 names");
        assert!(
            installs(&format!("deploy/config/{name}"), "etc/slungd/"),
            "{name} is not shipped"
        );
        assert!(
            conf_files.contains(format!("/etc/slungd/{name}").as_str()),
            "{name} is not a conffile"
        );
    }
    let scripts = deb["maintainer-scripts"]
        .as_str()
        .expect("maintainer-scripts is a folder");
    assert!(firmware.join(scripts).join("postinst").is_file());
}

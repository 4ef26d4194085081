"""The two targets the scenarios run against, each started in its own process group and stopped
with it: PX4 v1.15.4 SITL with its SIH physics (instance 5), and slung's emulator
(`slung-sim serve --drones 1 --udp PORT`)."""
import ctypes
import os
import shutil
import signal
import socket
import subprocess
import tarfile
import tempfile
import time
from pathlib import Path

WORKSPACE = Path(__file__).resolve().parents[2]
SHARED = WORKSPACE.parent / "shared"
PX4_INSTANCE = 5
# Instance i's onboard link sends to 127.0.0.1:14540+i (px4-rc.mavlink).
PX4_PORT = 14540 + PX4_INSTANCE
# Nothing listens here: keeps instance 5's uXRCE-DDS client off the agent other tests run on 8888.
PX4_DDS_PORT = 14659
EMULATOR_PORT = 14645
PR_SET_PDEATHSIG = 1

# The emulator's world for these checks: one drone whose load is light and on a cable long enough
# to stay slack, so the drone flies as PX4's SIH quadrotor (which carries nothing) does.
EMULATOR_WORLD = """[mission]
drones = 1
[world]
load_mass_kg = 0.05
cable_length_m = 6.0
"""


def port_free(port):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def die_with_parent():
    """In the child before exec: SIGTERM when the runner dies, however it dies (even SIGKILL,
    which leaves no chance to clean up), so no target outlives its runner."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def stop_group(proc, grace_s=3.0):
    """SIGTERM to the process group, SIGKILL after `grace_s`; waits for the leader."""
    if proc is None or proc.poll() is not None:
        return
    for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


class Px4Sih:
    """PX4 SITL, `bin/px4 -i 5` with PX4_SIMULATOR=sihsim, from the runtime in ../shared/px4."""

    name = "px4-sih"
    port = PX4_PORT

    def __init__(self, speed_factor=2.0, shared=SHARED, keep=False):
        self.speed_factor = speed_factor
        self.tgz = Path(shared) / "px4" / "px4-v1.15.4-sitl-bin.tgz"
        self.keep = keep
        self.proc = None
        self.run_dir = None
        self.log_path = None

    def start(self):
        if not self.tgz.is_file():
            raise RuntimeError(
                f"PX4 SITL runtime not found at {self.tgz}: it comes with ../shared/px4 "
                "(rebuild it with ../shared/px4/build.sh OUT_DIR)")
        if not port_free(self.port):
            raise RuntimeError(f"UDP 127.0.0.1:{self.port} is taken: is another PX4 instance 5 or "
                               "conformance run going?")
        self.run_dir = Path(tempfile.mkdtemp(prefix="slung-conformance-px4-"))
        px4 = self.run_dir / "px4"
        px4.mkdir()
        with tarfile.open(self.tgz) as tar:
            tar.extractall(px4, filter="tar")
        work = self.run_dir / str(PX4_INSTANCE)
        work.mkdir()
        env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim",
                   PX4_SIM_SPEED_FACTOR=f"{self.speed_factor:g}",
                   PX4_UXRCE_DDS_PORT=str(PX4_DDS_PORT))
        self.log_path = self.run_dir / "px4.log"
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [str(px4 / "bin" / "px4"), "-i", str(PX4_INSTANCE), "-d", str(px4 / "etc")],
                cwd=work, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True, preexec_fn=die_with_parent)

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def stop(self):
        stop_group(self.proc)
        self.proc = None
        if self.run_dir is not None and not self.keep:
            shutil.rmtree(self.run_dir, ignore_errors=True)
            self.run_dir = None

    def rc_switch(self, to):
        """An RC transmitter's mode switch: SITL here has none (COM_RC_IN_MODE 1: MAVLink stick
        input only), so the scenarios use MANUAL_CONTROL and DO_SET_MODE instead."""
        return None

    def describe(self):
        return {"target": self.name, "speed_factor": self.speed_factor, "instance": PX4_INSTANCE,
                "port": self.port}


def find_slung_sim():
    """The slung-sim binary: $SLUNG_SIM, else a release or debug build in the target directory."""
    if os.environ.get("SLUNG_SIM"):
        return Path(os.environ["SLUNG_SIM"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", WORKSPACE / "target"))
    for profile in ("release", "debug"):
        path = target / profile / "slung-sim"
        if path.is_file():
            return path
    return None


class Emulator:
    """`slung-sim serve --drones 1 --udp PORT --world FILE`, in real time."""

    name = "emulator"

    def __init__(self, binary=None, port=EMULATOR_PORT, keep=False):
        self.binary = Path(binary) if binary else None
        self.port = port
        self.keep = keep
        self.proc = None
        self.run_dir = None
        self.log_path = None

    def start(self):
        if not 14640 <= self.port <= 14660:
            raise RuntimeError(f"emulator port {self.port}: this suite uses 14640-14660 only")
        binary = self.binary or find_slung_sim()
        if binary is None:
            print("conformance: building slung-sim (cargo build --release -p slung-host-sim)",
                  flush=True)
            subprocess.run(["cargo", "build", "--release", "-p", "slung-host-sim", "--bin",
                            "slung-sim"], cwd=WORKSPACE, check=True)
            binary = find_slung_sim()
        if binary is None or not binary.is_file():
            raise RuntimeError(f"slung-sim not found ({binary}); pass --slung-sim PATH")
        if not port_free(self.port):
            raise RuntimeError(f"UDP 127.0.0.1:{self.port} is taken")
        self.run_dir = Path(tempfile.mkdtemp(prefix="slung-conformance-emu-"))
        world = self.run_dir / "world.toml"
        world.write_text(EMULATOR_WORLD)
        self.log_path = self.run_dir / "slung-sim.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            [str(binary), "serve", "--drones", "1", "--udp", str(self.port), "--world", str(world)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
            start_new_session=True, preexec_fn=die_with_parent, text=True, bufsize=1)
        # The vehicle line says the socket is open.
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"slung-sim exited before serving: see {self.log_path}")

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def rc_switch(self, to):
        """The pilot flips vehicle 1's RC mode switch (`rc 1 posctl|offboard` on stdin); returns
        the answer line."""
        self.proc.stdin.write(f"rc 1 {to}\n")
        self.proc.stdin.flush()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if line.startswith(("ok", "error")):
                return line.strip()
        return None

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                pass
        stop_group(self.proc)
        self.proc = None
        if getattr(self, "_log", None):
            self._log.close()
        if self.run_dir is not None and not self.keep:
            shutil.rmtree(self.run_dir, ignore_errors=True)
            self.run_dir = None

    def describe(self):
        return {"target": self.name, "port": self.port}

//! Byte links between an emulated autopilot and its client: pseudo-terminal, UDP (as PX4 SITL),
//! and in-memory for lockstep runs in one process. All are non-blocking.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A non-blocking byte link.
pub trait Link: Send {
    /// Reads what has arrived into `buf`; 0 if nothing (or no peer).
    fn recv(&mut self, buf: &mut [u8]) -> usize;
    /// Sends `bytes` if a peer is there; otherwise they are dropped, as on a serial line.
    fn send(&mut self, bytes: &[u8]);
    /// What a client connects to (pty slave path, UDP address, "memory").
    fn describe(&self) -> String;
}

/// The master side of a pseudo-terminal pair; the client opens the slave path.
///
/// While no process has the slave open Linux returns EIO on the master; the link then drops what
/// it would send, and picks up again when a client (re)opens the slave.
pub struct PtyLink {
    master: File,
    slave_path: PathBuf,
    connected: bool,
}

impl PtyLink {
    /// Opens a raw (no echo, no line discipline) pty pair and closes the slave end.
    pub fn open() -> io::Result<Self> {
        use nix::fcntl::{FcntlArg, OFlag, fcntl};
        use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
        let pty = nix::pty::openpty(None, None).map_err(io::Error::from)?;
        let mut t = tcgetattr(&pty.slave).map_err(io::Error::from)?;
        cfmakeraw(&mut t);
        tcsetattr(&pty.slave, SetArg::TCSANOW, &t).map_err(io::Error::from)?;
        let flags = OFlag::from_bits_truncate(fcntl(&pty.master, FcntlArg::F_GETFL).map_err(io::Error::from)?);
        fcntl(&pty.master, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK)).map_err(io::Error::from)?;
        let slave_path = nix::unistd::ttyname(&pty.slave).map_err(io::Error::from)?;
        drop(pty.slave);
        Ok(Self {
            master: File::from(pty.master),
            slave_path,
            connected: false,
        })
    }

    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// Whether a client had the slave open at the last read.
    pub fn connected(&self) -> bool {
        self.connected
    }
}

impl Link for PtyLink {
    fn recv(&mut self, buf: &mut [u8]) -> usize {
        match self.master.read(buf) {
            Ok(n) => {
                self.connected = true;
                n
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                self.connected = true;
                0
            }
            // EIO: no process has the slave open.
            Err(_) => {
                self.connected = false;
                0
            }
        }
    }

    fn send(&mut self, bytes: &[u8]) {
        if !self.connected {
            return;
        }
        // A full buffer (client not reading) drops the rest, as a UART would overrun.
        let mut rest = bytes;
        while !rest.is_empty() {
            match self.master.write(rest) {
                Ok(0) | Err(_) => break,
                Ok(n) => rest = &rest[n..],
            }
        }
    }

    fn describe(&self) -> String {
        self.slave_path.display().to_string()
    }
}

/// UDP as PX4 SITL does it: send to a fixed address until someone replies, then to whoever did.
pub struct UdpLink {
    socket: UdpSocket,
    peer: SocketAddr,
}

impl UdpLink {
    /// Binds an ephemeral port and sends to `remote` (e.g. 127.0.0.1:14540 for vehicle 1).
    pub fn open(remote: SocketAddr) -> io::Result<Self> {
        let socket = UdpSocket::bind("0.0.0.0:0")?;
        socket.set_nonblocking(true)?;
        Ok(Self { socket, peer: remote })
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }
}

impl Link for UdpLink {
    fn recv(&mut self, buf: &mut [u8]) -> usize {
        match self.socket.recv_from(buf) {
            Ok((n, from)) => {
                self.peer = from;
                n
            }
            Err(_) => 0,
        }
    }

    fn send(&mut self, bytes: &[u8]) {
        // Datagrams stay under a typical MTU; frames are never split across two.
        let mut start = 0;
        while start < bytes.len() {
            let end = frame_boundary(bytes, start, 1400);
            let _ = self.socket.send_to(&bytes[start..end], self.peer);
            start = end;
        }
    }

    fn describe(&self) -> String {
        match self.local_addr() {
            Ok(local) => format!("udp://{local}->{}", self.peer),
            Err(_) => format!("udp://->{}", self.peer),
        }
    }
}

/// The end of the longest run of whole MAVLink frames from `start` within `max` bytes (at least
/// one frame, so an oversized frame still goes out).
fn frame_boundary(bytes: &[u8], start: usize, max: usize) -> usize {
    let mut end = start;
    while end < bytes.len() {
        let len = frame_len(&bytes[end..]).unwrap_or(bytes.len() - end);
        if end + len - start > max && end > start {
            break;
        }
        end = (end + len).min(bytes.len());
    }
    end
}

/// The length of the MAVLink 1 or 2 frame starting `b`, once its header has arrived; `None` if
/// `b` does not start with a frame's start byte or the header is still short.
pub(crate) fn frame_len(b: &[u8]) -> Option<usize> {
    match (b.first()?, b.get(1)?) {
        (0xFD, len) => {
            let flags = *b.get(2)?;
            Some(12 + usize::from(*len) + if flags & 1 != 0 { 13 } else { 0 })
        }
        (0xFE, len) => Some(8 + usize::from(*len)),
        _ => None,
    }
}

type Pipe = Arc<Mutex<VecDeque<u8>>>;

fn lock(pipe: &Pipe) -> std::sync::MutexGuard<'_, VecDeque<u8>> {
    // A panic while holding the lock can only come from a panicking test; keep its data.
    pipe.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The autopilot's end of an in-memory link.
pub struct MemoryLink {
    to_vehicle: Pipe,
    to_client: Pipe,
}

/// The client's end of an in-memory link: write what the autopilot should receive, read what it sent.
#[derive(Clone)]
pub struct MemoryPeer {
    to_vehicle: Pipe,
    to_client: Pipe,
}

/// A connected in-memory pair.
pub fn memory_pair() -> (MemoryLink, MemoryPeer) {
    let to_vehicle = Pipe::default();
    let to_client = Pipe::default();
    (
        MemoryLink {
            to_vehicle: to_vehicle.clone(),
            to_client: to_client.clone(),
        },
        MemoryPeer { to_vehicle, to_client },
    )
}

impl Link for MemoryLink {
    fn recv(&mut self, buf: &mut [u8]) -> usize {
        let mut q = lock(&self.to_vehicle);
        let n = q.len().min(buf.len());
        for (dst, src) in buf.iter_mut().zip(q.drain(..n)) {
            *dst = src;
        }
        n
    }

    fn send(&mut self, bytes: &[u8]) {
        lock(&self.to_client).extend(bytes);
    }

    fn describe(&self) -> String {
        "memory".to_string()
    }
}

impl MemoryPeer {
    /// Everything the autopilot sent since the last call.
    pub fn take(&self) -> Vec<u8> {
        lock(&self.to_client).drain(..).collect()
    }

    /// Drops what the autopilot sent (a client not listening).
    pub fn discard(&self) {
        lock(&self.to_client).clear();
    }

    pub fn write(&self, bytes: &[u8]) {
        lock(&self.to_vehicle).extend(bytes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_pair_carries_bytes_both_ways() {
        let (mut link, peer) = memory_pair();
        peer.write(b"abc");
        let mut buf = [0u8; 8];
        assert_eq!(link.recv(&mut buf), 3);
        assert_eq!(&buf[..3], b"abc");
        link.send(b"xy");
        assert_eq!(peer.take(), b"xy");
        assert!(peer.take().is_empty());
    }

    #[test]
    fn pty_slave_can_be_closed_and_reopened() {
        let mut link = PtyLink::open().unwrap();
        let mut buf = [0u8; 64];
        assert_eq!(link.recv(&mut buf), 0);
        assert!(!link.connected(), "EIO while nobody has the slave open");
        for round in 0..2u8 {
            let mut slave = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .open(link.slave_path())
                .unwrap();
            slave.write_all(&[round, 0xFD]).unwrap();
            let mut got = Vec::new();
            for _ in 0..200 {
                let n = link.recv(&mut buf);
                got.extend_from_slice(&buf[..n]);
                if got.len() >= 2 {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            assert_eq!(got, [round, 0xFD]);
            link.send(b"hi");
            let mut back = [0u8; 2];
            slave.read_exact(&mut back).unwrap();
            assert_eq!(&back, b"hi");
            drop(slave);
            assert_eq!(link.recv(&mut buf), 0);
            assert!(!link.connected());
        }
    }

    #[test]
    fn udp_datagrams_split_only_between_frames() {
        let frame = |len: u8| {
            let mut f = vec![0xFD, len, 0];
            f.resize(12 + usize::from(len), 0);
            f
        };
        let bytes: Vec<u8> = (0..20).flat_map(|_| frame(200)).collect();
        let end = frame_boundary(&bytes, 0, 1400);
        assert_eq!(end, 6 * 212);
        let big = frame(255);
        assert_eq!(frame_boundary(&big, 0, 100), big.len());
    }

    #[test]
    fn udp_answers_whoever_replied() {
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut link = UdpLink::open(client.local_addr().unwrap()).unwrap();
        link.send(&frame_bytes());
        let mut buf = [0u8; 64];
        let (n, from) = client.recv_from(&mut buf).unwrap();
        assert_eq!(n, 12);
        let other = UdpSocket::bind("127.0.0.1:0").unwrap();
        other.send_to(b"x", from).unwrap();
        let mut got = 0;
        for _ in 0..200 {
            got = link.recv(&mut buf);
            if got > 0 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(got, 1);
        link.send(&frame_bytes());
        other.set_read_timeout(Some(std::time::Duration::from_secs(2))).unwrap();
        assert_eq!(other.recv_from(&mut buf).unwrap().0, 12);
    }

    fn frame_bytes() -> Vec<u8> {
        let mut f = vec![0xFD, 0, 0];
        f.resize(12, 0);
        f
    }
}

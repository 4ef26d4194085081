//! The byte streams PX4's simulator interface runs over: TCP, where PX4 SITL connects to the
//! simulator (port 4560 + instance), and a serial device, a Pixhawk's USB in HITL. Non-blocking;
//! unlike [`crate::px4::Link`], a closed stream is an error, since the autopilot is gone.

use std::fs::File;
use std::io::{self, Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::time::{Duration, Instant};

/// One autopilot's simulator link.
pub enum Transport {
    Tcp(TcpStream),
    Serial(File),
}

impl Transport {
    /// Waits up to `timeout` for PX4 SITL to connect to `listener`.
    pub fn accept(listener: &TcpListener, timeout: Duration) -> io::Result<Self> {
        listener.set_nonblocking(true)?;
        let deadline = Instant::now() + timeout;
        loop {
            match listener.accept() {
                Ok((stream, _)) => {
                    stream.set_nonblocking(true)?;
                    // Each step is a few small frames each way: Nagle would hold them back.
                    stream.set_nodelay(true)?;
                    return Ok(Self::Tcp(stream));
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    if Instant::now() >= deadline {
                        return Err(io::Error::new(io::ErrorKind::TimedOut, "no connection"));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Listens where PX4 SITL instance `instance` connects: 127.0.0.1:(4560 + instance).
    pub fn listen_for_instance(instance: u16) -> io::Result<TcpListener> {
        TcpListener::bind(SocketAddr::from((Ipv4Addr::LOCALHOST, sitl_port(instance)?)))
    }

    /// Opens a serial device raw at `baud` (a USB CDC device ignores the rate).
    pub fn open_serial(path: &Path, baud: u32) -> io::Result<Self> {
        use nix::fcntl::{FcntlArg, OFlag, fcntl};
        use nix::sys::termios::{SetArg, cfmakeraw, cfsetspeed, tcgetattr, tcsetattr};
        let file = std::fs::OpenOptions::new().read(true).write(true).open(path)?;
        let mut t = tcgetattr(&file).map_err(io::Error::from)?;
        cfmakeraw(&mut t);
        cfsetspeed(&mut t, baud_rate(baud)?).map_err(io::Error::from)?;
        tcsetattr(&file, SetArg::TCSANOW, &t).map_err(io::Error::from)?;
        let flags = OFlag::from_bits_truncate(fcntl(&file, FcntlArg::F_GETFL).map_err(io::Error::from)?);
        fcntl(&file, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK)).map_err(io::Error::from)?;
        Ok(Self::Serial(file))
    }

    /// What has arrived; `Ok(0)` if nothing yet, an error once the other end has gone.
    pub fn recv(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let got = match self {
            Self::Tcp(s) => s.read(buf),
            Self::Serial(f) => f.read(buf),
        };
        match got {
            Ok(0) => Err(io::Error::new(io::ErrorKind::UnexpectedEof, "closed by the autopilot")),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(e),
        }
    }

    /// Writes all of `bytes`, waiting while the stream is full (the autopilot reads it within
    /// a step; a stream full for a second means it has stopped).
    pub fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        let deadline = Instant::now() + Duration::from_secs(1);
        let mut rest = bytes;
        while !rest.is_empty() {
            let wrote = match self {
                Self::Tcp(s) => s.write(rest),
                Self::Serial(f) => f.write(rest),
            };
            match wrote {
                Ok(0) => return Err(io::Error::new(io::ErrorKind::WriteZero, "closed by the autopilot")),
                Ok(n) => rest = &rest[n..],
                Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => {
                    if Instant::now() >= deadline {
                        return Err(io::Error::new(io::ErrorKind::TimedOut, "the autopilot stopped reading"));
                    }
                    std::thread::sleep(Duration::from_micros(200));
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}

/// PX4 SITL's simulator port for `instance` (`px4-rc.simulator`: 4560 + instance).
pub fn sitl_port(instance: u16) -> io::Result<u16> {
    4560u16.checked_add(instance).ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("PX4 instance {instance} has no port"),
        )
    })
}

fn baud_rate(baud: u32) -> io::Result<nix::sys::termios::BaudRate> {
    use nix::sys::termios::BaudRate as B;
    Ok(match baud {
        57_600 => B::B57600,
        115_200 => B::B115200,
        230_400 => B::B230400,
        460_800 => B::B460800,
        500_000 => B::B500000,
        921_600 => B::B921600,
        1_000_000 => B::B1000000,
        1_500_000 => B::B1500000,
        2_000_000 => B::B2000000,
        3_000_000 => B::B3000000,
        other => {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!(
                    "baud rate {other} is not one of 57600, 115200, 230400, 460800, 500000, 921600, 1000000-3000000"
                ),
            ));
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_closed_tcp_stream_is_an_error_and_silence_is_not() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let client = TcpStream::connect(addr).unwrap();
        let mut t = Transport::accept(&listener, Duration::from_secs(5)).unwrap();
        let mut buf = [0u8; 16];
        assert_eq!(t.recv(&mut buf).unwrap(), 0);
        (&client).write_all(b"abc").unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut got = 0;
        while got == 0 && Instant::now() < deadline {
            got = t.recv(&mut buf).unwrap();
        }
        assert_eq!(&buf[..got], b"abc");
        drop(client);
        let deadline = Instant::now() + Duration::from_secs(5);
        let err = loop {
            match t.recv(&mut buf) {
                Err(e) => break e,
                Ok(_) if Instant::now() > deadline => panic!("no EOF"),
                Ok(_) => {}
            }
        };
        assert_eq!(err.kind(), io::ErrorKind::UnexpectedEof);
    }

    #[test]
    fn nobody_connecting_times_out() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let err = Transport::accept(&listener, Duration::from_millis(50)).err().unwrap();
        assert_eq!(err.kind(), io::ErrorKind::TimedOut);
    }

    #[test]
    fn an_unsupported_baud_rate_is_named() {
        let err = baud_rate(123).unwrap_err();
        assert!(err.to_string().contains("123"), "{err}");
    }
}

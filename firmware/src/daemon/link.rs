//! Byte transports for a MAVLink connection string: serial, UDP and TCP, reconnecting.
//!
//! A transport task moves received bytes into a pipe (read by the MAVLink framer) and writes
//! outgoing frames, one `Vec<u8>` per frame. UDP keeps datagram boundaries on the way out; on the
//! way in the framer resynchronises on its own, so the pipe may join datagrams.

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, DuplexStream};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::mpsc;

use super::config::Connection;

/// Outgoing frames buffered before new ones are dropped.
const OUT_QUEUE: usize = 256;
/// Pipe capacity between the transport and the framer.
const PIPE_BYTES: usize = 64 * 1024;
/// Wait between attempts to (re)open a transport.
const RETRY: Duration = Duration::from_secs(1);

/// A running transport: bytes in through `reader`, frames out through `writer`.
pub struct Link {
    pub reader: DuplexStream,
    pub writer: mpsc::Sender<Vec<u8>>,
}

/// Starts the transport task for `connection`; `name` labels its log lines (`autopilot`, `gcs`).
pub fn spawn(name: &'static str, connection: Connection) -> Link {
    let (reader, pipe) = tokio::io::duplex(PIPE_BYTES);
    let (writer, out) = mpsc::channel(OUT_QUEUE);
    tokio::spawn(run(name, connection, pipe, out));
    Link { reader, writer }
}

async fn run(name: &'static str, connection: Connection, mut pipe: DuplexStream, mut out: mpsc::Receiver<Vec<u8>>) {
    loop {
        let result = match &connection {
            Connection::Serial { path, baud } => match open_serial(path, *baud) {
                Ok(port) => {
                    tracing::info!(link = name, %connection, "link up");
                    stream(port, &mut pipe, &mut out).await
                }
                Err(e) => Err(e),
            },
            Connection::TcpOut(addr) => match TcpStream::connect(addr).await {
                Ok(s) => {
                    tracing::info!(link = name, %connection, "link up");
                    stream(s, &mut pipe, &mut out).await
                }
                Err(e) => Err(e),
            },
            Connection::TcpIn(addr) => match TcpListener::bind(addr).await {
                Ok(listener) => serve_tcp(name, listener, &mut pipe, &mut out).await,
                Err(e) => Err(e),
            },
            Connection::UdpIn(addr) => match UdpSocket::bind(addr).await {
                Ok(socket) => {
                    tracing::info!(link = name, %connection, "link listening");
                    datagrams(socket, None, &mut pipe, &mut out).await
                }
                Err(e) => Err(e),
            },
            Connection::UdpOut(addr) => match udp_out(*addr).await {
                Ok(socket) => {
                    tracing::info!(link = name, %connection, "link up");
                    datagrams(socket, Some(*addr), &mut pipe, &mut out).await
                }
                Err(e) => Err(e),
            },
        };
        match result {
            Ok(Closed::Daemon) => return,
            Ok(Closed::Peer) => tracing::warn!(link = name, %connection, "link down: closed by the other end"),
            Err(e) => tracing::warn!(link = name, %connection, error = %e, "link down"),
        }
        tokio::time::sleep(RETRY).await;
        // Frames queued while down would arrive stale.
        while out.try_recv().is_ok() {}
    }
}

/// Why a transport stopped without an I/O error.
enum Closed {
    /// The daemon dropped its end: stop for good.
    Daemon,
    /// The remote side closed: reconnect.
    Peer,
}

fn open_serial(path: &str, baud: u32) -> std::io::Result<tokio_serial::SerialStream> {
    use tokio_serial::SerialPortBuilderExt;
    tokio_serial::new(path, baud)
        .open_native_async()
        .map_err(|e| std::io::Error::other(format!("serial port {path}: {e}")))
}

async fn udp_out(addr: SocketAddr) -> std::io::Result<UdpSocket> {
    let local: SocketAddr = if addr.is_ipv4() {
        SocketAddr::from(([0, 0, 0, 0], 0))
    } else {
        SocketAddr::from(([0u16; 8], 0))
    };
    UdpSocket::bind(local).await
}

async fn serve_tcp(
    name: &'static str,
    listener: TcpListener,
    pipe: &mut DuplexStream,
    out: &mut mpsc::Receiver<Vec<u8>>,
) -> std::io::Result<Closed> {
    loop {
        let (s, from) = listener.accept().await?;
        tracing::info!(link = name, %from, "link up: client connected");
        match stream(s, pipe, out).await {
            Ok(Closed::Peer) => tracing::warn!(link = name, %from, "link down: client left"),
            Err(e) => tracing::warn!(link = name, %from, error = %e, "link down"),
            Ok(Closed::Daemon) => return Ok(Closed::Daemon),
        }
    }
}

/// Pumps a byte stream (serial port, TCP connection) both ways until it closes.
async fn stream<S: AsyncRead + AsyncWrite + Unpin>(
    mut s: S,
    pipe: &mut DuplexStream,
    out: &mut mpsc::Receiver<Vec<u8>>,
) -> std::io::Result<Closed> {
    let mut buf = [0u8; 2048];
    loop {
        tokio::select! {
            n = s.read(&mut buf) => {
                let n = n?;
                if n == 0 {
                    return Ok(Closed::Peer);
                }
                if pipe.write_all(&buf[..n]).await.is_err() {
                    return Ok(Closed::Daemon);
                }
            }
            frame = out.recv() => {
                let Some(frame) = frame else { return Ok(Closed::Daemon) };
                s.write_all(&frame).await?;
            }
        }
    }
}

/// Pumps datagrams both ways; without a fixed `remote`, answers whoever sent last (udpin).
async fn datagrams(
    socket: UdpSocket,
    mut remote: Option<SocketAddr>,
    pipe: &mut DuplexStream,
    out: &mut mpsc::Receiver<Vec<u8>>,
) -> std::io::Result<Closed> {
    let fixed = remote.is_some();
    let mut buf = [0u8; 65_536];
    loop {
        tokio::select! {
            r = socket.recv_from(&mut buf) => {
                let (n, from) = match r {
                    Ok(x) => x,
                    // ICMP port unreachable from an earlier send: the other end is not up yet.
                    Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                    Err(e) => return Err(e),
                };
                if !fixed {
                    remote = Some(from);
                }
                if pipe.write_all(&buf[..n]).await.is_err() {
                    return Ok(Closed::Daemon);
                }
            }
            frame = out.recv() => {
                let Some(frame) = frame else { return Ok(Closed::Daemon) };
                if let Some(to) = remote
                    && let Err(e) = socket.send_to(&frame, to).await
                    && e.kind() != std::io::ErrorKind::ConnectionRefused
                {
                    return Err(e);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn udp_out_sends_frames_and_pipes_replies() {
        let peer = UdpSocket::bind("127.0.0.1:0").await.expect("bind");
        let addr = peer.local_addr().expect("addr");
        let mut link = spawn("test", Connection::UdpOut(addr));
        link.writer.send(vec![1, 2, 3]).await.expect("send");
        let mut buf = [0u8; 16];
        let (n, from) = tokio::time::timeout(Duration::from_secs(5), peer.recv_from(&mut buf))
            .await
            .expect("datagram in time")
            .expect("recv");
        assert_eq!(&buf[..n], &[1, 2, 3]);
        peer.send_to(&[9, 8], from).await.expect("reply");
        let mut got = [0u8; 2];
        tokio::time::timeout(Duration::from_secs(5), link.reader.read_exact(&mut got))
            .await
            .expect("reply in time")
            .expect("read");
        assert_eq!(got, [9, 8]);
    }
}

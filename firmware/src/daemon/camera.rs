//! Marker observations from the camera pipeline, a separate process, over a local UDP socket.
//!
//! # Format
//! One UDP datagram to `[camera].listen` = one `MarkerObservation` (proto/msg/MarkerObservation.msg),
//! CDR-encapsulated as on the bus: the 4 bytes `00 01 00 00`, then XCDR1 little-endian:
//!
//! | offset | field              | type          |
//! |-------:|--------------------|---------------|
//! | 4      | `timestamp`        | u64, µs       |
//! | 12     | `timestamp_sample` | u64, µs: capture time on the autopilot's clock (as `vehicle_odometry.timestamp`) |
//! | 20     | `drone_id`         | u8            |
//! | 21     | `camera_id`        | u8            |
//! | 22     | `marker_id`        | u16           |
//! | 24     | `corners_px`       | 8 × f32: (u, v) of the four corners in OpenCV's IPPE_SQUARE order |
//!
//! 56 bytes in all. A datagram that does not decode is counted and logged, never fatal.
//! `drone_id` is overwritten with this daemon's id: the socket is local, the camera is ours.
//! The daemon reads the socket at its steps, so an observation waits up to one step.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

use slung_proto::Message;
use slung_proto::msg::MarkerObservation;

/// The camera socket, read at the daemon's steps rather than by a task of its own: an observation
/// waits at most for the next step (20 ms at 50 Hz odometry), and 30 frames a second from each of
/// three cameras then wake nobody. An age needs no correction for the wait: the capture time is
/// on the autopilot's clock and the publication is stamped when the step reads it.
pub struct CameraSocket {
    socket: UdpSocket,
    addr: SocketAddr,
    drone_id: u8,
    undecodable: u64,
}

impl CameraSocket {
    /// Binds the camera socket (non-blocking).
    pub fn bind(addr: SocketAddr, drone_id: u8) -> anyhow::Result<Self> {
        let socket = UdpSocket::bind(addr)
            .and_then(|s| s.set_nonblocking(true).map(|()| s))
            .map_err(|e| anyhow::anyhow!("camera.listen udp:{addr}: {e}"))?;
        tracing::info!(%addr, "camera socket listening");
        Ok(Self {
            socket,
            addr,
            drone_id,
            undecodable: 0,
        })
    }

    /// The next observation waiting, if any; datagrams that do not decode are counted, logged
    /// and skipped.
    pub fn try_recv(&mut self) -> Option<MarkerObservation> {
        let mut buf = [0u8; 1500];
        loop {
            let n = match self.socket.recv(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return None,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    tracing::warn!(addr = %self.addr, error = %e, "camera socket read failed");
                    return None;
                }
            };
            match decode(&buf[..n], self.drone_id) {
                Ok(obs) => return Some(obs),
                Err(e) => {
                    self.undecodable += 1;
                    tracing::warn!(bytes = n, undecodable = self.undecodable, error = %e, "undecodable camera datagram");
                }
            }
        }
    }
}

fn decode(datagram: &[u8], drone_id: u8) -> Result<MarkerObservation, slung_proto::WireError> {
    let mut obs = MarkerObservation::decode_cdr_encapsulated(datagram)?;
    obs.drone_id = drone_id;
    Ok(obs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documented_layout_matches_the_encoder() {
        let obs = MarkerObservation {
            timestamp: 1,
            timestamp_sample: 2,
            drone_id: 9,
            camera_id: 3,
            marker_id: 0x0102,
            corners_px: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0],
        };
        let mut buf = [0u8; 64];
        let n = obs.encode_cdr_encapsulated(&mut buf).expect("fits");
        assert_eq!(n, 56);
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        assert_eq!(buf[12], 2);
        assert_eq!(buf[21], 3);
        assert_eq!(&buf[22..24], &[0x02, 0x01]);
        assert_eq!(&buf[24..28], &1.0f32.to_le_bytes());
        let back = decode(&buf[..n], 1).expect("decodes");
        assert_eq!(back.drone_id, 1);
        assert_eq!(back.corners_px, obs.corners_px);
        assert!(decode(&buf[..20], 1).is_err());
    }

    #[test]
    fn the_socket_gives_what_waits_in_order_and_skips_what_does_not_decode() {
        let mut camera = CameraSocket::bind("127.0.0.1:0".parse().unwrap(), 2).expect("binds");
        let to = camera.socket.local_addr().unwrap();
        assert!(camera.try_recv().is_none(), "nothing sent yet");
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut buf = [0u8; 64];
        for k in 0..3u64 {
            let obs = MarkerObservation {
                timestamp_sample: 100 + k,
                ..MarkerObservation::default()
            };
            let n = obs.encode_cdr_encapsulated(&mut buf).unwrap();
            sender.send_to(&buf[..n], to).unwrap();
            if k == 1 {
                sender.send_to(b"not an observation", to).unwrap();
            }
        }
        // Loopback delivers at once, but give the kernel a moment all the same.
        let mut got = Vec::new();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
        while got.len() < 3 && std::time::Instant::now() < deadline {
            match camera.try_recv() {
                Some(o) => got.push(o),
                None => std::thread::sleep(std::time::Duration::from_millis(1)),
            }
        }
        assert_eq!(
            got.iter().map(|o| o.timestamp_sample).collect::<Vec<_>>(),
            [100, 101, 102]
        );
        assert!(got.iter().all(|o| o.drone_id == 2));
        assert_eq!(camera.undecodable, 1);
        assert!(camera.try_recv().is_none());
    }
}

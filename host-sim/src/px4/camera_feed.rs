//! The camera pipeline's output as the companion computer receives it: each drone's marker
//! observations, one UDP datagram per observation, to that drone's daemon.
//!
//! A datagram is one `slung_proto::msg::MarkerObservation`, CDR-encapsulated (`00 01 00 00` and
//! XCDR1 little-endian), corners in OpenCV's IPPE_SQUARE order (the world's camera already
//! reports them so), `timestamp_sample` the capture time on the autopilot's clock (the world's
//! time, as in the odometry the autopilots stream).

use std::io;
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};

use slung_proto::msg::MarkerObservation;
use slung_proto::wire::Message;

use crate::world;

/// The marker on the load (one marker, so one id).
pub const MARKER_ID: u16 = 0;

/// A world observation as the proto message, `now_us` being when it is sent.
pub fn to_proto(obs: &world::MarkerObservation, now_us: u64) -> MarkerObservation {
    let mut corners_px = [0.0f32; 8];
    for (k, [u, v]) in obs.corners_px.iter().enumerate() {
        corners_px[2 * k] = *u;
        corners_px[2 * k + 1] = *v;
    }
    MarkerObservation {
        timestamp: now_us,
        timestamp_sample: obs.capture_timestamp_us,
        drone_id: obs.drone,
        camera_id: obs.camera_id,
        marker_id: MARKER_ID,
        corners_px,
    }
}

/// Sends vehicle i's observations to its daemon's socket.
pub struct CameraFeed {
    socket: UdpSocket,
    /// Vehicle i's destination is `destinations[i - 1]`.
    destinations: Vec<SocketAddr>,
    /// Datagrams that could not be sent (no such port, socket error).
    pub send_errors: u64,
    pub sent: u64,
}

impl CameraFeed {
    /// Vehicle i (1..=vehicles) to 127.0.0.1:(base_port + i - 1), as `slung-sim serve --camera-udp`.
    pub fn open(base_port: u16, vehicles: u8) -> io::Result<Self> {
        let destinations = (0..u16::from(vehicles))
            .map(|k| {
                base_port
                    .checked_add(k)
                    .map(|port| SocketAddr::from((Ipv4Addr::LOCALHOST, port)))
                    .ok_or_else(|| io::Error::other(format!("camera port {base_port} + {k} is past 65535")))
            })
            .collect::<io::Result<_>>()?;
        Self::to(destinations)
    }

    /// Vehicle i to `destinations[i - 1]`.
    pub fn to(destinations: Vec<SocketAddr>) -> io::Result<Self> {
        let socket = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0))?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            destinations,
            send_errors: 0,
            sent: 0,
        })
    }

    /// Where vehicle `drone`'s observations go.
    pub fn destination(&self, drone: u8) -> Option<SocketAddr> {
        self.destinations.get(usize::from(drone).checked_sub(1)?).copied()
    }

    /// Sends one observation; a daemon that is not listening loses it, as a camera process would.
    pub fn send(&mut self, obs: &world::MarkerObservation, now_us: u64) {
        let Some(to) = self.destination(obs.drone) else {
            self.send_errors += 1;
            return;
        };
        let msg = to_proto(obs, now_us);
        let mut buf = [0u8; 4 + MarkerObservation::CDR_SIZE + 8];
        match msg.encode_cdr_encapsulated(&mut buf) {
            Ok(n) => match self.socket.send_to(&buf[..n], to) {
                Ok(_) => self.sent += 1,
                Err(_) => self.send_errors += 1,
            },
            Err(_) => self.send_errors += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn observation() -> world::MarkerObservation {
        world::MarkerObservation {
            capture_timestamp_us: 1_000,
            drone: 2,
            camera_id: 0,
            corners_px: [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]],
        }
    }

    #[test]
    fn observation_keeps_corner_order_and_capture_time() {
        let m = to_proto(&observation(), 5_000);
        assert_eq!(m.corners_px, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert_eq!((m.timestamp, m.timestamp_sample, m.drone_id), (5_000, 1_000, 2));
    }

    #[test]
    fn datagram_reaches_the_vehicles_port_cdr_encapsulated() {
        let rx = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
        rx.set_read_timeout(Some(std::time::Duration::from_secs(5))).unwrap();
        let port = rx.local_addr().unwrap().port();
        // Vehicle 2 sends to base + 1.
        let mut feed = CameraFeed::open(port - 1, 2).unwrap();
        assert_eq!(feed.destination(3), None);
        feed.send(&observation(), 5_000);
        let mut buf = [0u8; 256];
        let n = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..4], &[0, 1, 0, 0]);
        let m = MarkerObservation::decode_cdr(&buf[4..n]).unwrap();
        assert_eq!(m, to_proto(&observation(), 5_000));
        assert_eq!((feed.sent, feed.send_errors), (1, 0));
    }
}

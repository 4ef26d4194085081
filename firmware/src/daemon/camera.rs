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

use tokio::net::UdpSocket;
use tokio::sync::mpsc;

use slung_proto::Message;
use slung_proto::msg::MarkerObservation;

/// Binds the camera socket and forwards every observation that decodes.
pub async fn listen(addr: std::net::SocketAddr, drone_id: u8) -> anyhow::Result<mpsc::Receiver<MarkerObservation>> {
    let socket = UdpSocket::bind(addr)
        .await
        .map_err(|e| anyhow::anyhow!("camera.listen udp:{addr}: {e}"))?;
    tracing::info!(%addr, "camera socket listening");
    let (tx, rx) = mpsc::channel(64);
    tokio::spawn(async move {
        let mut buf = [0u8; 1500];
        let mut undecodable = 0u64;
        loop {
            let n = match socket.recv(&mut buf).await {
                Ok(n) => n,
                Err(e) => {
                    tracing::warn!(error = %e, "camera socket read failed");
                    continue;
                }
            };
            match decode(&buf[..n], drone_id) {
                Ok(obs) => {
                    if tx.send(obs).await.is_err() {
                        return;
                    }
                }
                Err(e) => {
                    undecodable += 1;
                    tracing::warn!(bytes = n, undecodable, error = %e, "undecodable camera datagram");
                }
            }
        }
    });
    Ok(rx)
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
}

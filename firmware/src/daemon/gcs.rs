//! MAVLink forward for QGroundControl: the autopilot's frames out to `[gcs].forward`, QGC's bytes
//! back to the autopilot untouched. QGC sees the drone as if it were connected directly.

use tokio::io::AsyncReadExt;
use tokio::sync::mpsc;

use super::config::Connection;
use super::link;

/// Frames from the autopilot buffered for QGC before new ones are dropped.
pub const TAP_QUEUE: usize = 256;

/// Starts the forward: `from_autopilot` carries the autopilot's raw frames, `to_autopilot` takes
/// QGC's bytes.
pub fn spawn(forward: Connection, mut from_autopilot: mpsc::Receiver<Vec<u8>>, to_autopilot: mpsc::Sender<Vec<u8>>) {
    let link::Link { mut reader, writer } = link::spawn("gcs", forward);
    tokio::spawn(async move {
        while let Some(frame) = from_autopilot.recv().await {
            // Best effort, as the GCS link is.
            let _ = writer.try_send(frame);
        }
    });
    tokio::spawn(async move {
        let mut buf = [0u8; 2048];
        loop {
            match reader.read(&mut buf).await {
                // The transport task is gone: the daemon is stopping.
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    let _ = to_autopilot.try_send(buf[..n].to_vec());
                }
            }
        }
    });
}

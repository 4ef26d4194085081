//! The peer and ground-station link: Zenoh, with proto messages as CDR-encapsulated payloads.
//!
//! Key expressions are `<key_prefix>/<source>/<topic>`: `source` is a drone id (`1`..`N`) or `gcs`,
//! `topic` the message's default ULog/uORB topic (`peer_status`, `ground_command`, ...). Payloads are
//! `Message::encode_cdr_encapsulated` bytes (header `00 01 00 00`), as ROS 2 over Zenoh carries them.
//! A payload that does not decode is counted and logged with its key, never a panic.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::{Context, anyhow, bail};
use slung_proto::AnyMessage;
use slung_proto::wire::{CDR_LE_HEADER, Message};
use tokio::sync::mpsc;
use zenoh::sample::Locality;

use super::config::{BusConfig, BusMode};

/// Messages a subscriber buffers before new ones are dropped (and counted).
const SUBSCRIBER_QUEUE: usize = 256;

/// Zenoh starts five tokio runtimes of its own, six threads, and every message handed from one
/// to the next wakes a thread. A drone's few hundred small messages a second need one: this
/// value of Zenoh's `ZENOH_RUNTIME` hands the other four runtimes over to its `app` runtime.
pub const ZENOH_RUNTIME_ONE_THREAD: &str =
    "(rx: (handover: app), tx: (handover: app), acc: (handover: app), net: (handover: app))";

/// `(name, value)` to set in the environment before Zenoh starts, unless the user set
/// `ZENOH_RUNTIME` already: Zenoh reads its runtime layout only from there.
pub fn zenoh_runtime_env() -> Option<(&'static str, &'static str)> {
    const NAME: &str = "ZENOH_RUNTIME";
    std::env::var_os(NAME)
        .is_none()
        .then_some((NAME, ZENOH_RUNTIME_ONE_THREAD))
}

/// One Zenoh session with slung's key layout.
pub struct Bus {
    session: zenoh::Session,
    key_prefix: String,
    counters: Arc<Counters>,
    /// Declared once per key: Zenoh then keeps the key's routing instead of resolving it per put.
    publishers: Mutex<HashMap<String, Arc<zenoh::pubsub::Publisher<'static>>>>,
}

/// One message from the bus, with who sent it.
#[derive(Debug, Clone)]
pub struct Received {
    /// `"1"`..`"N"` for a drone, `"gcs"` for the ground station.
    pub source: String,
    pub message: AnyMessage,
    /// When it came off the network: a reader that takes it later can still date it.
    pub arrived: std::time::Instant,
}

#[derive(Debug, Default)]
struct Counters {
    undecodable: AtomicU64,
    dropped: AtomicU64,
}

impl Bus {
    /// Opens a Zenoh session for the `[bus]` table: the optional `zenoh_config` file first (TLS,
    /// authentication), then our mode, endpoints and scouting on top.
    pub async fn open(cfg: &BusConfig) -> anyhow::Result<Bus> {
        let mut config = match &cfg.zenoh_config {
            Some(path) => {
                zenoh::Config::from_file(path).map_err(|e| anyhow!("bus.zenoh_config {}: {e}", path.display()))?
            }
            None => zenoh::Config::default(),
        };
        let mode = match cfg.mode {
            BusMode::Peer => "peer",
            BusMode::Client => "client",
        };
        insert(&mut config, "mode", &json(mode)?)?;
        insert(&mut config, "listen/endpoints", &json(&cfg.listen)?)?;
        insert(&mut config, "connect/endpoints", &json(&cfg.connect)?)?;
        insert(
            &mut config,
            "scouting/multicast/enabled",
            if cfg.multicast_scouting { "true" } else { "false" },
        )?;
        let session = zenoh::open(config)
            .await
            .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
        tracing::info!(mode, listen = ?cfg.listen, connect = ?cfg.connect, "bus up");
        Ok(Bus {
            session,
            key_prefix: cfg.key_prefix.clone(),
            counters: Arc::default(),
            publishers: Mutex::default(),
        })
    }

    /// Publishes `message` under `<prefix>/<source>/<topic>` with the type's default topic.
    pub async fn publish<M: Message>(&self, source: &str, message: &M) -> anyhow::Result<()> {
        self.publish_on(source, M::topic(), message).await
    }

    /// [`Bus::publish`] on another of the type's topics (`vehicle_mocap_odometry` for a
    /// VehicleOdometry, say).
    pub async fn publish_on<M: Message>(&self, source: &str, topic: &str, message: &M) -> anyhow::Result<()> {
        check_chunk("source", source)?;
        check_chunk("topic", topic)?;
        if !M::TOPICS.contains(&topic) {
            bail!("bus topic `{topic}` does not carry {}", M::TYPE_NAME);
        }
        let key = format!("{}/{source}/{topic}", self.key_prefix);
        let mut payload = vec![0u8; M::CDR_SIZE + CDR_LE_HEADER.len()];
        let n = message
            .encode_cdr_encapsulated(&mut payload)
            .with_context(|| format!("encoding {} for {key}", M::TYPE_NAME))?;
        payload.truncate(n);
        let publisher = self.publisher(&key).await?;
        publisher
            .put(payload)
            .await
            .map_err(|e| anyhow!("publishing on {key}: {e}"))
    }

    async fn publisher(&self, key: &str) -> anyhow::Result<Arc<zenoh::pubsub::Publisher<'static>>> {
        if let Some(p) = self.publishers_lock().get(key) {
            return Ok(Arc::clone(p));
        }
        let publisher = self
            .session
            .declare_publisher(key.to_string())
            // Our own subscriptions listen to peers only.
            .allowed_destination(Locality::Remote)
            .await
            .map_err(|e| anyhow!("declaring a publisher on {key}: {e}"))?;
        let publisher = Arc::new(publisher);
        self.publishers_lock().insert(key.to_string(), Arc::clone(&publisher));
        Ok(publisher)
    }

    fn publishers_lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<zenoh::pubsub::Publisher<'static>>>> {
        // A panic while holding the lock leaves only a cache behind: keep using it.
        self.publishers.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Delivers every message on `<prefix>/<source_pattern>/<topic>`.
    ///
    /// `source_pattern` is `"*"` (every source), a drone id (`"2"`) or `"gcs"`; `topic` a proto
    /// topic such as `"peer_status"`. Only other sessions' messages arrive, never this one's own. The
    /// subscription lasts as long as the session; when the receiver is dropped, later messages are
    /// discarded.
    pub async fn subscribe(&self, source_pattern: &str, topic: &str) -> anyhow::Result<mpsc::Receiver<Received>> {
        if source_pattern != "*" {
            check_chunk("source pattern", source_pattern)?;
        }
        check_chunk("topic", topic)?;
        let Some(type_name) = AnyMessage::type_of_topic(topic) else {
            bail!("bus topic `{topic}`: no proto message has this topic");
        };
        let key = format!("{}/{source_pattern}/{topic}", self.key_prefix);
        let prefix = format!("{}/", self.key_prefix);
        let (tx, rx) = mpsc::channel(SUBSCRIBER_QUEUE);
        let counters = Arc::clone(&self.counters);
        self.session
            .declare_subscriber(&key)
            .allowed_origin(Locality::Remote)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let payload = sample.payload().to_bytes();
                match decode(&prefix, key, type_name, &payload) {
                    Ok(received) => {
                        if tx.try_send(received).is_err() && !tx.is_closed() {
                            let n = counters.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                            tracing::warn!(key, dropped = n, "bus subscriber queue full, message dropped");
                        }
                    }
                    Err(e) => {
                        let n = counters.undecodable.fetch_add(1, Ordering::Relaxed) + 1;
                        tracing::warn!(key, undecodable = n, error = %e, "undecodable bus payload");
                    }
                }
            })
            .background()
            .await
            .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
        Ok(rx)
    }

    /// Payloads received so far that did not decode.
    pub fn undecodable_count(&self) -> u64 {
        self.counters.undecodable.load(Ordering::Relaxed)
    }

    /// Closes the session (and every subscription).
    pub async fn close(self) -> anyhow::Result<()> {
        self.session
            .close()
            .await
            .map_err(|e| anyhow!("closing the Zenoh session: {e}"))
    }
}

fn json<T: serde::Serialize + ?Sized>(value: &T) -> anyhow::Result<String> {
    serde_json::to_string(value).context("serializing a Zenoh config value")
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> anyhow::Result<()> {
    config
        .insert_json5(key, value)
        .map_err(|e| anyhow!("Zenoh config key {key} = {value}: {e}"))
}

/// A key chunk we build keys from: non-empty, no `/`, no wildcards.
fn check_chunk(what: &str, chunk: &str) -> anyhow::Result<()> {
    if chunk.is_empty() || chunk.contains(['/', '*', '$', '?', '#']) {
        bail!("bus {what} `{chunk}`: must be a non-empty key chunk without / * $ ? #");
    }
    Ok(())
}

/// Splits `<prefix>/<source>/<topic>` and decodes the CDR-encapsulated payload.
fn decode(prefix: &str, key: &str, type_name: &str, payload: &[u8]) -> anyhow::Result<Received> {
    let source = key
        .strip_prefix(prefix)
        .and_then(|rest| rest.split_once('/'))
        .map(|(source, _topic)| source)
        .ok_or_else(|| anyhow!("key is not <prefix>/<source>/<topic>"))?;
    let message = AnyMessage::decode_cdr_encapsulated(type_name, payload).map_err(|e| anyhow!("{e}"))?;
    Ok(Received {
        source: source.to_string(),
        message,
        arrived: std::time::Instant::now(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_proto::msg::{GroundCommand, PeerStatus};

    fn encapsulated<M: Message>(m: &M) -> Vec<u8> {
        let mut buf = vec![0u8; M::CDR_SIZE + 4];
        let n = m
            .encode_cdr_encapsulated(&mut buf)
            .expect("buffer sized for the message");
        buf.truncate(n);
        buf
    }

    #[test]
    fn decode_names_source_and_message() {
        let status = PeerStatus {
            drone_id: 2,
            sequence: 7,
            ..PeerStatus::default()
        };
        let r = decode("slung/", "slung/2/peer_status", "PeerStatus", &encapsulated(&status)).expect("valid payload");
        assert_eq!(r.source, "2");
        assert_eq!(r.message, AnyMessage::PeerStatus(status));
        // DDS writers pad the payload to a multiple of 4 bytes (GroundCommand's is 10).
        let command = GroundCommand {
            timestamp: 5,
            target_drone: 0,
            command: GroundCommand::COMMAND_LAND,
        };
        let mut padded = encapsulated(&command);
        assert_eq!(padded.len(), 4 + 10);
        padded.extend([0u8; 2]);
        let r = decode("slung/", "slung/gcs/ground_command", "GroundCommand", &padded).expect("padded payload");
        assert_eq!(r.message, AnyMessage::GroundCommand(command));
    }

    #[test]
    fn decode_refuses_short_wrong_header_and_garbage() {
        let good = encapsulated(&PeerStatus::default());
        assert!(decode("slung/", "slung/2/peer_status", "PeerStatus", &good[..good.len() - 5]).is_err());
        let mut big_endian = good.clone();
        big_endian[1] = 0x00;
        assert!(decode("slung/", "slung/2/peer_status", "PeerStatus", &big_endian).is_err());
        assert!(decode("slung/", "slung/2/peer_status", "PeerStatus", &[]).is_err());
        assert!(decode("slung/", "other/2/peer_status", "PeerStatus", &good).is_err());
    }

    #[test]
    fn key_chunks_with_wildcards_or_slashes_are_refused() {
        assert!(check_chunk("source", "1").is_ok());
        assert!(check_chunk("source", "gcs").is_ok());
        for bad in ["", "a/b", "*", "**", "a$b"] {
            assert!(check_chunk("source", bad).is_err(), "{bad:?}");
        }
    }
}

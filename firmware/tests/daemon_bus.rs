//! Two Bus instances on loopback exchange a PeerStatus and a GroundCommand; a bus does not hear
//! itself.

use std::time::Duration;

use slung_firmware::daemon::config::{BusConfig, BusMode};
use slung_firmware::daemon::{Bus, Received};
use slung_proto::AnyMessage;
use slung_proto::msg::{GroundCommand, PeerStatus};
use tokio::sync::mpsc::Receiver;
use tokio::time::timeout;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

fn loopback(listen: u16, connect: Option<u16>) -> BusConfig {
    BusConfig {
        mode: BusMode::Peer,
        listen: vec![format!("tcp/127.0.0.1:{listen}")],
        connect: connect.map(|p| format!("tcp/127.0.0.1:{p}")).into_iter().collect(),
        multicast_scouting: false,
        key_prefix: "slungtest".into(),
        zenoh_config: None,
    }
}

/// Publishes until one message arrives: the two sessions need a moment to connect and to
/// propagate the subscription, and Zenoh does not queue for subscribers it does not know yet.
async fn publish_until_received<M: slung_proto::Message>(
    bus: &Bus,
    source: &str,
    message: &M,
    rx: &mut Receiver<Received>,
) -> Received {
    timeout(Duration::from_secs(20), async {
        loop {
            bus.publish(source, message).await.expect("publish");
            if let Ok(Some(r)) = timeout(Duration::from_millis(200), rx.recv()).await {
                return r;
            }
        }
    })
    .await
    .expect("message delivered within 20 s")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_buses_exchange_peer_status_and_ground_command() {
    let (pa, pb) = (free_port(), free_port());
    let a = Bus::open(&loopback(pa, None)).await.expect("bus a");
    let b = Bus::open(&loopback(pb, Some(pa))).await.expect("bus b");

    let mut statuses = b.subscribe("*", "peer_status").await.expect("subscribe");
    let status = PeerStatus {
        timestamp: 12_345,
        drone_id: 1,
        sequence: 42,
        position: [1.0, -2.0, -3.5],
        ..PeerStatus::default()
    };
    // `a` listens too: its own publications must not come back to it (each would wake the daemon).
    let mut own = a.subscribe("*", "peer_status").await.expect("subscribe");
    let r = publish_until_received(&a, "1", &status, &mut statuses).await;
    assert_eq!(r.source, "1");
    assert_eq!(r.message, AnyMessage::PeerStatus(status));
    assert!(own.try_recv().is_err(), "a bus received its own publication");

    let mut commands = a.subscribe("gcs", "ground_command").await.expect("subscribe");
    let command = GroundCommand {
        timestamp: 99,
        target_drone: 0,
        command: GroundCommand::COMMAND_LAND,
    };
    let r = publish_until_received(&b, "gcs", &command, &mut commands).await;
    assert_eq!(r.source, "gcs");
    assert_eq!(r.message, AnyMessage::GroundCommand(command));

    a.close().await.expect("close a");
    b.close().await.expect("close b");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn subscribing_to_an_unknown_topic_is_an_error() {
    let bus = Bus::open(&loopback(free_port(), None)).await.expect("bus");
    let err = bus.subscribe("*", "no_such_topic").await.expect_err("unknown topic");
    assert!(err.to_string().contains("no_such_topic"), "{err}");
    bus.close().await.expect("close");
}

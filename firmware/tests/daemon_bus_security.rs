//! The bus's access control, configured through `[bus] zenoh_config` as a deployment would: Zenoh's
//! user/password authentication and mutual TLS, on loopback. A node with the right credentials (or
//! a certificate from the fleet's CA) hears the others; one with a wrong password (or trusting
//! another CA) hears nothing.
//!
//! `data/tls/` holds a test CA's certificate, one node certificate signed by it (CN localhost, SAN
//! 127.0.0.1) with its key, and an unrelated CA's certificate, made with
//! `openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1` and `openssl x509 -req`.
//! They guard nothing.

use std::path::{Path, PathBuf};
use std::time::Duration;

use slung_firmware::daemon::config::{BusConfig, BusMode};
use slung_firmware::daemon::{Bus, Received};
use slung_proto::AnyMessage;
use slung_proto::msg::PeerStatus;
use tokio::sync::mpsc::Receiver;
use tokio::time::timeout;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

fn tls_file(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/tls")
        .join(name)
        .display()
        .to_string()
}

/// A scratch directory for one test's Zenoh config files.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("slung-bus-security-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch directory");
    dir
}

fn node(dir: &Path, name: &str, zenoh_json5: &str, listen: Vec<String>, connect: Vec<String>) -> BusConfig {
    let path = dir.join(format!("{name}.json5"));
    std::fs::write(&path, zenoh_json5).expect("zenoh config written");
    BusConfig {
        mode: BusMode::Peer,
        listen,
        connect,
        multicast_scouting: false,
        key_prefix: "slungsec".into(),
        zenoh_config: Some(path),
    }
}

fn status(sequence: u32) -> PeerStatus {
    PeerStatus {
        timestamp: 1,
        drone_id: 2,
        sequence,
        ..PeerStatus::default()
    }
}

/// Publishes every 100 ms for up to `within`; the first message `rx` receives, if any.
async fn heard(bus: &Bus, rx: &mut Receiver<Received>, within: Duration) -> Option<Received> {
    timeout(within, async {
        for sequence in 0u32.. {
            bus.publish("2", &status(sequence)).await.expect("publish");
            if let Ok(Some(r)) = timeout(Duration::from_millis(100), rx.recv()).await {
                return r;
            }
        }
        unreachable!("u32 sequences outlast the timeout")
    })
    .await
    .ok()
}

fn usrpwd(user: &str, password: &str, dictionary: Option<&Path>) -> String {
    let dictionary = dictionary.map_or(String::new(), |d| {
        format!(", dictionary_file: {:?}", d.display().to_string())
    });
    format!("{{ transport: {{ auth: {{ usrpwd: {{ user: {user:?}, password: {password:?}{dictionary} }} }} }} }}")
}

/// Node `a` listens on `scheme`/127.0.0.1 with the Zenoh config `a`; a node connecting with
/// `outsider` is not heard within 3 s, one connecting with `member` is, within 20 s.
async fn only_the_member_is_heard(test: &str, scheme: &str, a: &str, outsider: &str, member: &str) {
    let dir = scratch(test);
    let endpoint = vec![format!("{scheme}/127.0.0.1:{}", free_port())];
    let a = Bus::open(&node(&dir, "a", a, endpoint.clone(), vec![]))
        .await
        .expect("bus a");
    let mut at_a = a.subscribe("*", "peer_status").await.expect("subscribe");

    let outsider = Bus::open(&node(&dir, "outsider", outsider, vec![], endpoint.clone()))
        .await
        .expect("a bus opens even when its peer refuses it");
    let got_through = heard(&outsider, &mut at_a, Duration::from_secs(3)).await;
    assert!(got_through.is_none(), "{test}: the outsider was heard");
    outsider.close().await.expect("close the outsider");

    let member = Bus::open(&node(&dir, "member", member, vec![], endpoint))
        .await
        .expect("the member's bus");
    let r = heard(&member, &mut at_a, Duration::from_secs(20))
        .await
        .unwrap_or_else(|| panic!("{test}: the member is not heard"));
    assert_eq!(r.source, "2");
    assert!(matches!(r.message, AnyMessage::PeerStatus(s) if s.drone_id == 2));
    member.close().await.expect("close the member");
    a.close().await.expect("close a");
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_a_node_with_the_right_password_is_heard() {
    let users = scratch("usrpwd-dictionary").join("users.txt");
    std::fs::write(&users, "drone2:right-password\n").expect("dictionary written");
    only_the_member_is_heard(
        "usrpwd",
        "tcp",
        &usrpwd("drone1", "a-password", Some(&users)),
        &usrpwd("drone2", "wrong-password", None),
        &usrpwd("drone2", "right-password", None),
    )
    .await;
    std::fs::remove_dir_all(users.parent().expect("in its directory")).ok();
}

fn mutual_tls(root_ca: &str) -> String {
    let (ca, cert, key) = (tls_file(root_ca), tls_file("node.pem"), tls_file("node-key.pem"));
    format!(
        "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {ca:?}, listen_certificate: {cert:?}, \
         listen_private_key: {key:?}, connect_certificate: {cert:?}, connect_private_key: {key:?}, \
         enable_mtls: true }} }} }} }}"
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_mutual_tls_only_a_node_trusting_the_fleet_ca_is_heard() {
    only_the_member_is_heard(
        "tls",
        "tls",
        &mutual_tls("ca.pem"),
        &mutual_tls("other-ca.pem"),
        &mutual_tls("ca.pem"),
    )
    .await;
}

//! The same behaviour from both transports.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::ice::IceTransport;
use super::local::LocalTransport;
use super::{ActorId, Topic, Transport};

fn unique_prefix(tag: &str) -> String {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
    format!("test-{tag}-{}-{}", std::process::id(), t % 1_000_000_000)
}

fn transports(tag: &str) -> Vec<(&'static str, Arc<dyn Transport>)> {
    vec![
        ("local", Arc::new(LocalTransport::new(2))),
        ("iceoryx2", Arc::new(IceTransport::new(&unique_prefix(tag), 2))),
    ]
}

#[test]
fn messages_arrive_in_order_without_loss_through_a_small_queue() {
    for (name, t) in transports("order") {
        let rx_ep = t.endpoint(ActorId::Learner).unwrap();
        let mut sub = rx_ep.subscriber(Topic::Fragments, 2).unwrap();
        let mut waiter = rx_ep.waiter().unwrap();
        let t2 = Arc::clone(&t);
        let sender = std::thread::spawn(move || {
            let ep = t2.endpoint(ActorId::Env(0)).expect("sender endpoint");
            let mut publ = ep.publisher(Topic::Fragments, 1024).expect("sender publisher");
            for i in 0..50u32 {
                // Sizes vary, some beyond the initial maximum.
                let len = 8 + (i as usize * 97) % 3000;
                publ.send_with(len, &mut |buf| {
                    buf[..4].copy_from_slice(&i.to_le_bytes());
                    buf[len - 1] = 0xAB;
                })
                .unwrap_or_else(|e| panic!("send {i}: {e}"));
            }
        });
        let mut got = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let finished = sender.is_finished();
            while sub
                .recv_with(&mut |b| {
                    assert_eq!(*b.last().unwrap(), 0xAB, "{name}: payload end");
                    got.push(u32::from_le_bytes(b[..4].try_into().unwrap()));
                })
                .unwrap()
            {}
            if got.len() >= 50 || finished || Instant::now() > deadline {
                break;
            }
            // A slow receiver: the sender must block, not drop.
            std::thread::sleep(Duration::from_millis(1));
            waiter.wait(Duration::from_millis(20)).unwrap();
        }
        sender.join().expect("sender thread");
        assert_eq!(got, (0..50).collect::<Vec<_>>(), "{name}");
    }
}

#[test]
fn a_send_rings_the_receivers_waiter() {
    for (name, t) in transports("ring") {
        let rx_ep = t.endpoint(ActorId::Env(1)).unwrap();
        let mut sub = rx_ep.subscriber(Topic::Replies(1), 4).unwrap();
        let mut waiter = rx_ep.waiter().unwrap();
        assert!(!waiter.wait(Duration::from_millis(10)).unwrap(), "{name}: nothing sent yet");
        let ep = t.endpoint(ActorId::Inference).unwrap();
        let mut publ = ep.publisher(Topic::Replies(1), 64).unwrap();
        publ.send_bytes(b"hello").unwrap();
        assert!(waiter.wait(Duration::from_secs(5)).unwrap(), "{name}: rung");
        assert_eq!(sub.recv_bytes().unwrap().as_deref(), Some(&b"hello"[..]), "{name}");
        assert_eq!(sub.recv_bytes().unwrap(), None, "{name}");
        // Env actor 0 is not a receiver of replies/1.
        let mut other = t.endpoint(ActorId::Env(0)).unwrap().waiter().unwrap();
        publ.send_bytes(b"again").unwrap();
        assert!(!other.wait(Duration::from_millis(20)).unwrap(), "{name}: wrong waiter rung");
    }
}

#[test]
fn a_late_weights_subscriber_gets_the_newest_weights() {
    for (name, t) in transports("weights") {
        let ep = t.endpoint(ActorId::Learner).unwrap();
        let mut publ = ep.publisher(Topic::Weights, 64).unwrap();
        publ.send_bytes(b"v1").unwrap();
        publ.send_bytes(b"v2").unwrap();
        let mut sub = t.endpoint(ActorId::Inference).unwrap().subscriber(Topic::Weights, 2).unwrap();
        if name == "local" {
            // At once; iceoryx2 delivers its kept sample on the publisher's next send.
            assert_eq!(sub.recv_bytes().unwrap().as_deref(), Some(&b"v2"[..]), "{name}");
        }
        // Newest wins: the learner never blocks on a slow reader.
        for i in 0..10u8 {
            publ.send_bytes(&[i]).unwrap();
        }
        let mut last = None;
        while let Some(m) = sub.recv_bytes().unwrap() {
            last = Some(m);
        }
        assert_eq!(last.as_deref(), Some(&[9u8][..]), "{name}");
    }
}

#[test]
fn control_reaches_every_actor_and_runs_do_not_collide() {
    let a = IceTransport::new(&unique_prefix("runa"), 2);
    let b = IceTransport::new(&unique_prefix("runb"), 2);
    let mut sub_a = a.endpoint(ActorId::Env(0)).unwrap().subscriber(Topic::Control, 4).unwrap();
    let mut sub_a1 = a.endpoint(ActorId::Env(1)).unwrap().subscriber(Topic::Control, 4).unwrap();
    let mut sub_b = b.endpoint(ActorId::Env(0)).unwrap().subscriber(Topic::Control, 4).unwrap();
    let mut publ = a.endpoint(ActorId::Supervisor).unwrap().publisher(Topic::Control, 16).unwrap();
    publ.send_bytes(b"stop").unwrap();
    assert_eq!(sub_a.recv_bytes().unwrap().as_deref(), Some(&b"stop"[..]));
    assert_eq!(sub_a1.recv_bytes().unwrap().as_deref(), Some(&b"stop"[..]));
    assert_eq!(sub_b.recv_bytes().unwrap(), None, "another run's prefix must not see it");
}

#[test]
fn messages_written_in_place_copy_nothing_and_prepared_ones_are_counted() {
    for (name, t) in transports("copies") {
        let ep = t.endpoint(ActorId::Env(0)).unwrap();
        let _sub = t.endpoint(ActorId::Inference).unwrap().subscriber(Topic::Frames, 4).unwrap();
        let mut publ = ep.publisher(Topic::Frames, 4096).unwrap();
        publ.send_with(4096, &mut |b| b.fill(7)).unwrap();
        assert_eq!(publ.bytes_copied(), 0, "{name}: send_with writes in place");
        publ.send_bytes(&[1u8; 100]).unwrap();
        assert_eq!(publ.bytes_copied(), 100, "{name}: send_bytes copies its message");
    }
}

/// Zenoh between two sessions over 127.0.0.1: every message arrives, in
/// order, whole, and rings the receiving endpoint's waiter.
#[test]
fn zenoh_delivers_every_message_in_order_between_two_sessions() {
    use super::zenoh_link::ZenohSession;
    use super::{Endpoint, Topic};
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let server = ZenohSession::listen(&ep, &crate::runtime::cluster::auth::Auth::None).expect("listen");
    let client = ZenohSession::connect(&ep, &crate::runtime::cluster::auth::Auth::None).expect("connect");
    let prefix = unique_prefix("zenoh");
    let rx = server.endpoint(&prefix);
    let mut sub = rx.subscriber(Topic::Fragments, 4).unwrap();
    let mut waiter = rx.waiter().unwrap();
    let tx = client.endpoint(&prefix);
    let mut publ = tx.publisher(Topic::Fragments, 1024).unwrap();
    // Until the subscription has reached the client, a put finds no subscriber:
    // probe with numbered messages until one arrives, then send the real ones.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut probes = 0u32;
    loop {
        publ.send_bytes(&u32::MAX.to_le_bytes()).unwrap();
        probes += 1;
        if waiter.wait(Duration::from_millis(100)).unwrap() {
            break;
        }
        assert!(Instant::now() < deadline, "no probe arrived in 30 s ({probes} sent)");
    }
    while sub.recv_bytes().unwrap().is_some() {}
    for i in 0..200u32 {
        let len = 8 + (i as usize * 131) % 70_000;
        publ.send_with(len, &mut |b| {
            b[..4].copy_from_slice(&i.to_le_bytes());
            b[len - 1] = 0xCD;
        })
        .unwrap();
    }
    let mut got = Vec::new();
    while got.len() < 200 && Instant::now() < deadline {
        waiter.wait(Duration::from_millis(100)).unwrap();
        while let Some(b) = sub.recv_bytes().unwrap() {
            let i = u32::from_le_bytes(b[..4].try_into().unwrap());
            if i == u32::MAX {
                continue; // a late probe
            }
            assert_eq!(b.len(), 8 + (i as usize * 131) % 70_000, "message {i}: length");
            assert_eq!(*b.last().unwrap(), 0xCD, "message {i}: payload end");
            got.push(i);
        }
    }
    assert_eq!(got, (0..200).collect::<Vec<_>>());
    client.close();
    server.close();
}

/// Zenoh user/password: a client with the learner's entry gets a session
/// (and its messages through), one with a wrong password or none gets no
/// session at all, and the refusals are counted from Zenoh's traces.
#[test]
fn zenoh_sessions_need_a_user_and_password_of_the_dictionary() {
    use super::zenoh_link::ZenohSession;
    use crate::runtime::cluster::auth;
    let dir = std::env::temp_dir().join(format!("colonav-zenoh-auth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (dict, right, wrong) = (dir.join("dict"), dir.join("right"), dir.join("wrong"));
    std::fs::write(&dict, "host-a:pw-a\nhost-b:pw-b\n").unwrap();
    std::fs::write(&right, "host-b:pw-b\n").unwrap();
    std::fs::write(&wrong, "host-b:pw-a\n").unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let refusals = auth::refusal_watch();
    let before = refusals.count.load(std::sync::atomic::Ordering::SeqCst);
    let server = ZenohSession::listen(&ep, &auth::accept(&dict, "test").unwrap()).expect("listen");
    let peers_within = |s: &ZenohSession, limit: Duration| {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if s.peers() > 0 {
                return true;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        false
    };
    for creds in [Some(&wrong), None] {
        let auth = creds.map_or(auth::Auth::None, |p| auth::open(p, "test").unwrap());
        let client = ZenohSession::connect(&ep, &auth).expect("connect");
        assert!(!peers_within(&client, Duration::from_secs(3)), "{creds:?}: got a session");
        client.close();
    }
    assert!(refusals.count.load(std::sync::atomic::Ordering::SeqCst) >= before + 2, "refusals not counted");
    let client = ZenohSession::connect(&ep, &auth::open(&right, "test").unwrap()).expect("connect");
    assert!(peers_within(&client, Duration::from_secs(20)), "the right credentials got no session");
    client.close();
    server.close();
    let _ = std::fs::remove_dir_all(&dir);
}

use ed25519_dalek::SigningKey;
use proptest::prelude::*;

use super::*;

const SWARM: u32 = 7;

fn key(seed: u8) -> SigningKey {
    SigningKey::from_bytes(&[seed; 32])
}

fn sealer(sender: u32) -> Sealer {
    Sealer::new(SWARM, sender, 100, key(sender as u8 + 1))
}

fn opener(channel: Channel) -> Opener {
    Opener::new(
        SWARM,
        channel,
        (0..4).map(|i| (i, key(i as u8 + 1).verifying_key())),
        Freshness::default(),
        RateLimit::default(),
    )
}

#[test]
fn a_sealed_frame_opens_to_its_payload_once() {
    let mut s = sealer(2);
    let mut o = opener(Channel::Radio);
    let bytes = s.seal(Channel::Radio, 10.0, b"envelope").unwrap();
    assert_eq!(bytes.len(), 8 + OVERHEAD);
    let opened = o.open(&bytes, 10.1, Some(2)).unwrap();
    assert_eq!(opened.payload, b"envelope");
    assert_eq!(opened.header.sender, 2);
    assert_eq!(opened.header.seq, 1);
    assert_eq!(
        o.open(&bytes, 10.2, Some(2)),
        Err(SealError::Replayed { boot: 100, seq: 1 })
    );
    assert_eq!(o.stats().believed, 1);
    assert_eq!(o.stats().refused.get("replayed"), Some(&1));
}

#[test]
fn every_check_refuses_with_its_own_reason() {
    let mut s = sealer(1);
    let mut o = opener(Channel::Radio);
    let radio = s.seal(Channel::Radio, 5.0, b"x").unwrap();
    let setpoint = s.seal(Channel::Setpoint, 5.0, b"x").unwrap();
    assert!(matches!(
        o.open(&setpoint, 5.0, None),
        Err(SealError::WrongChannel { .. })
    ));
    let mut other_swarm = Sealer::new(SWARM + 1, 1, 100, key(2));
    let foreign = other_swarm.seal(Channel::Radio, 5.0, b"x").unwrap();
    assert!(matches!(
        o.open(&foreign, 5.0, None),
        Err(SealError::WrongSwarm { .. })
    ));
    assert_eq!(
        o.open(&radio, 5.0, Some(3)),
        Err(SealError::SenderMismatch {
            sender: 1,
            origin: 3
        })
    );
    let mut stranger = Sealer::new(SWARM, 9, 100, key(10));
    let unknown = stranger.seal(Channel::Radio, 5.0, b"x").unwrap();
    assert_eq!(
        o.open(&unknown, 5.0, None),
        Err(SealError::UnknownSender(9))
    );
    assert!(matches!(
        o.open(&radio, 7.5, None),
        Err(SealError::Stale { .. })
    ));
    assert!(matches!(
        o.open(&radio, 4.0, None),
        Err(SealError::FromFuture { .. })
    ));
    assert_eq!(
        o.open(&radio, f64::NAN, None),
        Err(SealError::NonFiniteTime)
    );
    assert_eq!(
        o.open(b"\x01\x07plain", 5.0, None).unwrap_err().reason(),
        "unsealed"
    );
    assert!(
        o.open(&radio, 5.0, Some(1)).is_ok(),
        "and it was fine after all"
    );
    assert_eq!(
        s.seal(Channel::Radio, f64::INFINITY, b"x"),
        Err(SealError::NonFiniteTime)
    );
}

#[test]
fn a_forger_with_a_valid_header_and_its_own_key_is_refused_and_moves_nothing() {
    // Agent 3 holds its own key and seals as agent 0, e.g. to keep a dead agent 0 alive.
    let mut forger = Sealer::new(SWARM, 0, 1_000, key(4));
    let mut honest = sealer(0);
    let mut o = opener(Channel::Radio);
    for i in 0..10 {
        let forged = forger
            .seal(Channel::Radio, 1.0 + f64::from(i), b"alive")
            .unwrap();
        assert_eq!(
            o.open(&forged, 1.0 + f64::from(i), None),
            Err(SealError::BadSignature)
        );
    }
    // The forged frames claimed a later boot and higher numbers: the honest sender's
    // first frame is still believed, because the window only moves on verified frames.
    let real = honest.seal(Channel::Radio, 11.0, b"real").unwrap();
    assert_eq!(o.open(&real, 11.0, None).unwrap().payload, b"real");
    assert_eq!(o.stats().refused.get("bad_signature"), Some(&10));
}

#[test]
fn a_restarted_sender_is_believed_and_its_old_frames_are_not() {
    let mut o = opener(Channel::Setpoint);
    let mut first = Sealer::new(SWARM, 2, 100, key(3));
    let old = first.seal(Channel::Setpoint, 1.0, b"a").unwrap();
    o.open(&old, 1.0, Some(2)).unwrap();
    let mut second = Sealer::new(SWARM, 2, 200, key(3));
    let new = second.seal(Channel::Setpoint, 1.5, b"b").unwrap();
    o.open(&new, 1.5, Some(2)).unwrap();
    let older = first.seal(Channel::Setpoint, 1.6, b"c").unwrap();
    assert!(matches!(
        o.open(&older, 1.6, Some(2)),
        Err(SealError::Replayed { boot: 100, .. })
    ));
}

#[test]
fn a_flood_of_valid_frames_is_held_to_the_rate_and_spares_other_senders() {
    let mut o = opener(Channel::Radio);
    let mut flooder = sealer(3);
    let mut honest = sealer(1);
    let (mut flood_believed, mut honest_believed) = (0, 0);
    let mut buf = Vec::new();
    // 10 000 frames per second from agent 3 for one second, one frame every 50 ms
    // from agent 1.
    for i in 0..10_000u32 {
        let now = f64::from(i) * 1e-4;
        flooder
            .seal_into(Channel::Radio, now, b"flood", &mut buf)
            .unwrap();
        if o.open(&buf, now, Some(3)).is_ok() {
            flood_believed += 1;
        }
        if i % 500 == 0 {
            honest
                .seal_into(Channel::Radio, now, b"round", &mut buf)
                .unwrap();
            if o.open(&buf, now, Some(1)).is_ok() {
                honest_believed += 1;
            }
        }
    }
    let limit = RateLimit::default();
    assert!(f64::from(flood_believed) <= limit.burst + limit.rate + 1.0);
    assert_eq!(honest_believed, 20);
    assert!(o.stats().refused["rate_limited"] >= 9_000);
}

proptest! {
    /// Any change of a sealed frame, of any one bit, is refused (a change of the time
    /// may make it stale instead of unsigned; it is never believed).
    #[test]
    fn no_bit_of_a_frame_can_change(payload in proptest::collection::vec(any::<u8>(), 0..200), bit in 0usize..10_000) {
        let mut s = sealer(1);
        let mut o = opener(Channel::Radio);
        let mut bytes = s.seal(Channel::Radio, 3.0, &payload).unwrap();
        let bit = bit % (bytes.len() * 8);
        bytes[bit / 8] ^= 1 << (bit % 8);
        prop_assert!(o.open(&bytes, 3.0, None).is_err());
        prop_assert_eq!(o.stats().believed, 0);
    }

    /// Whatever the bytes, opening refuses with a typed error or believes, and never
    /// panics.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let mut o = opener(Channel::Radio);
        prop_assert!(o.open(&bytes, 1.0, None).is_err());
    }
}

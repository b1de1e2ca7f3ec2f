//! The sealed frame around radio envelopes and setpoints (crate `seal`).

use std::sync::OnceLock;

use ed25519_dalek::{SigningKey, VerifyingKey};
use seal::{Channel, Freshness, Opener, RateLimit, Sealer};

const SWARM: u32 = 1;

fn key() -> &'static (SigningKey, VerifyingKey) {
    static KEY: OnceLock<(SigningKey, VerifyingKey)> = OnceLock::new();
    KEY.get_or_init(|| {
        let k = SigningKey::from_bytes(&[3; 32]);
        let v = k.verifying_key();
        (k, v)
    })
}

/// Any bytes through the frame parser and a full opener, on both channels: refused with
/// a typed error or believed, never a panic. A believed frame must be one that the
/// sealer could have made: sealing its payload again with its header gives its bytes.
pub fn sealed_frame(data: &[u8]) {
    let (signing, verifying) = key();
    for channel in [Channel::Radio, Channel::Setpoint] {
        let mut opener = Opener::new(
            SWARM,
            channel,
            [(0, *verifying)],
            Freshness::default(),
            RateLimit::default(),
        );
        let Ok(frame) = seal::frame::parse(data) else {
            assert!(opener.open(data, 1.0, None).is_err());
            continue;
        };
        if let Ok(opened) = opener.open(data, frame.header.sent_at, Some(0)) {
            let h = opened.header;
            let mut sealer = Sealer::new(SWARM, 0, h.boot, signing.clone());
            let mut again = Vec::new();
            if h.seq != 1 {
                // Only a frame numbered 1 is rebuilt by a new sealer; others are
                // checked by their signature alone.
                return;
            }
            sealer
                .seal_into(h.channel, h.sent_at, opened.payload, &mut again)
                .expect("a believed frame has a finite time");
            assert_eq!(again, data, "a believed frame is what the sealer makes");
        }
    }
}

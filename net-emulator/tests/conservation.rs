//! Property: every attempt and every duplicate ends in exactly one counted fate, over random
//! configurations, positions, fault timelines and live faults; the run replays from its seed.

use nalgebra::Vector3;
use net_emulator::{
    Counters, Delivery, Fault, FaultEvent, Latency, Loss, LossBand, NodeId, Radio, RadioConfig,
};
use proptest::prelude::*;

const MAX_NODES: NodeId = 6;

fn probability() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(1.0), 0.0..=1.0]
}

fn latency() -> impl Strategy<Value = Latency> {
    prop_oneof![
        (0.0..0.05).prop_map(|s| Latency::Fixed { s }),
        (0.0..0.02, 0.0..0.05).prop_map(|(lo, w)| Latency::Uniform { lo, hi: lo + w }),
        (0.0..0.02, 0.0..0.02).prop_map(|(mean, std)| Latency::Normal { mean, std }),
    ]
}

fn config() -> impl Strategy<Value = RadioConfig> {
    let latency = latency();
    let loss = prop_oneof![
        Just(Loss::None),
        probability().prop_map(|p| Loss::Bernoulli { p }),
        (probability(), probability(), probability(), probability()).prop_map(|(a, b, c, d)| {
            Loss::GilbertElliott {
                p_good_to_bad: a,
                p_bad_to_good: b,
                loss_good: c,
                loss_bad: d,
            }
        }),
    ];
    (
        0.5..5.0f64,
        proptest::option::of(0.0..0.99f64),
        latency,
        loss,
        probability(),
        proptest::option::of(1e3..1e6f64),
        1..5usize,
    )
        .prop_map(
            |(range, band, latency, loss, duplication, bandwidth_bps, queue_limit)| RadioConfig {
                range,
                loss_band: band.map(|f| LossBand { inner: f * range }),
                latency,
                loss,
                duplication,
                bandwidth_bps,
                queue_limit,
            },
        )
}

fn node() -> impl Strategy<Value = NodeId> {
    0..MAX_NODES + 1
}

fn fault() -> impl Strategy<Value = Fault> {
    prop_oneof![
        proptest::collection::vec(proptest::collection::vec(node(), 0..4), 0..3)
            .prop_map(|groups| Fault::Partition { groups }),
        proptest::collection::vec(proptest::collection::vec(node(), 0..4), 0..3)
            .prop_map(|groups| Fault::OneWayPartition { groups }),
        Just(Fault::Heal),
        probability().prop_map(|p| Fault::Loss { p }),
        latency().prop_map(|latency| Fault::Latency { latency }),
        node().prop_map(|node| Fault::Crash { node }),
        node().prop_map(|node| Fault::Restart { node }),
    ]
}

/// Partitions from the timeline must list each node once.
fn timeline_fault() -> impl Strategy<Value = Fault> {
    fault().prop_map(|f| match f {
        Fault::Partition { groups } => {
            let mut seen = std::collections::BTreeSet::new();
            let groups = groups
                .into_iter()
                .map(|g| g.into_iter().filter(|n| seen.insert(*n)).collect())
                .collect();
            Fault::Partition { groups }
        }
        other => other,
    })
}

#[derive(Debug, Clone)]
enum Op {
    Broadcast {
        dt: f64,
        from: NodeId,
        size: usize,
        positions: Vec<(NodeId, [f64; 3])>,
    },
    Poll {
        dt: f64,
    },
    Live(Fault),
}

fn op() -> impl Strategy<Value = Op> {
    let position = (node(), [-4.0..4.0f64, -4.0..4.0f64, -1.0..1.0f64]);
    prop_oneof![
        4 => (0.0..0.02f64, node(), 0..300usize, proptest::collection::vec(position, 0..8))
            .prop_map(|(dt, from, size, positions)| Op::Broadcast { dt, from, size, positions }),
        2 => (0.0..0.05f64).prop_map(|dt| Op::Poll { dt }),
        1 => fault().prop_map(Op::Live),
    ]
}

fn sum_per_node(radio: &Radio) -> Counters {
    let mut s = Counters::default();
    for c in radio.counters().per_node.values() {
        s.sent += c.sent;
        s.rejected += c.rejected;
        s.attempts += c.attempts;
        s.duplicated += c.duplicated;
        s.delivered += c.delivered;
        s.lost_range += c.lost_range;
        s.lost_random += c.lost_random;
        s.lost_burst += c.lost_burst;
        s.lost_partition += c.lost_partition;
        s.lost_crashed += c.lost_crashed;
        s.dropped_queue += c.dropped_queue;
        s.in_flight += c.in_flight;
    }
    s
}

fn check(radio: &Radio, expected_attempts: u64) -> Result<(), TestCaseError> {
    let c = radio.counters();
    prop_assert!(c.total.is_balanced(), "unbalanced: {:?}", c.total);
    prop_assert_eq!(c.total.attempts, expected_attempts);
    prop_assert_eq!(c.total.in_flight, radio.in_flight() as u64);
    prop_assert_eq!(sum_per_node(radio), c.total);
    for (node, per) in &c.per_node {
        prop_assert!(per.is_balanced(), "node {} unbalanced: {:?}", node, per);
    }
    Ok(())
}

fn run(
    config: &RadioConfig,
    faults: &[FaultEvent],
    seed: u64,
    ops: &[Op],
) -> Result<Vec<Delivery>, TestCaseError> {
    let mut radio = Radio::new(config.clone(), faults.to_vec(), seed)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let mut now = 0.0;
    let mut attempts = 0u64;
    let mut out: Vec<Delivery> = Vec::new();
    let mut positions = Vec::new();
    for op in ops {
        match op {
            Op::Broadcast {
                dt,
                from,
                size,
                positions: given,
            } => {
                now += dt;
                positions.clear();
                positions.extend(
                    given
                        .iter()
                        .map(|(id, p)| (*id, Vector3::new(p[0], p[1], p[2]))),
                );
                let mut ids: Vec<NodeId> = given.iter().map(|(id, _)| *id).collect();
                ids.sort_unstable();
                ids.dedup();
                attempts += ids.iter().filter(|&&id| id != *from).count() as u64;
                radio.broadcast(now, *from, &vec![0xA5; *size], &positions);
            }
            Op::Poll { dt } => {
                now += dt;
                while let Some(d) = radio.poll_delivery(now) {
                    prop_assert!(d.at <= now);
                    out.push(d);
                }
            }
            Op::Live(fault) => radio.apply_fault(fault),
        }
        check(&radio, attempts)?;
    }
    while let Some(d) = radio.poll_delivery(f64::INFINITY) {
        out.push(d);
    }
    check(&radio, attempts)?;
    prop_assert_eq!(radio.in_flight(), 0);
    prop_assert_eq!(radio.counters().total.delivered, out.len() as u64);
    prop_assert!(
        out.windows(2).all(|w| w[0].at <= w[1].at),
        "deliveries out of time order"
    );
    Ok(out)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn every_fate_is_counted_once_and_runs_replay_from_the_seed(
        config in config(),
        faults in proptest::collection::vec((0.0..1.0f64, timeline_fault()), 0..8),
        seed in any::<u64>(),
        ops in proptest::collection::vec(op(), 0..120),
    ) {
        let faults: Vec<FaultEvent> = faults.into_iter().map(|(at, fault)| FaultEvent { at, fault }).collect();
        let first = run(&config, &faults, seed, &ops)?;
        let second = run(&config, &faults, seed, &ops)?;
        prop_assert_eq!(first, second);
    }
}

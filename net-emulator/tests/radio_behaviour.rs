//! Behaviour of the radio model: range, latency, loss, faults, bandwidth, determinism.

use nalgebra::Vector3;
use net_emulator::{
    Delivery, Fault, FaultEvent, Latency, Loss, LossBand, NodeId, Radio, RadioConfig,
};

fn at(x: f64) -> Vector3<f64> {
    Vector3::new(x, 0.0, 0.0)
}

fn radio(config: RadioConfig) -> Radio {
    Radio::new(config, Vec::new(), 7).expect("valid config")
}

fn drain(radio: &mut Radio, now: f64) -> Vec<Delivery> {
    std::iter::from_fn(|| radio.poll_delivery(now)).collect()
}

/// Two nodes 1 m apart; sends `n` numbered frames 0 -> 1, one every `dt`, polling as it goes.
fn numbered_link(radio: &mut Radio, n: u32, dt: f64) -> Vec<Delivery> {
    let positions = [(0, at(0.0)), (1, at(1.0))];
    let mut out = Vec::new();
    for i in 0..n {
        let now = f64::from(i) * dt;
        radio.broadcast(now, 0, &i.to_le_bytes(), &positions);
        out.extend(std::iter::from_fn(|| radio.poll_delivery(now)));
    }
    out.extend(drain(radio, f64::INFINITY));
    out
}

fn index(d: &Delivery) -> u32 {
    let mut b = [0; 4];
    b.copy_from_slice(&d.bytes[..4]);
    u32::from_le_bytes(b)
}

#[test]
fn range_includes_the_disk_and_its_edge_and_nothing_beyond() {
    let mut r = radio(RadioConfig::default());
    let positions = [
        (0, at(0.0)),
        (1, at(2.9)),
        (2, at(3.0)),
        (3, at(3.0001)),
        (4, Vector3::new(0.0, 0.0, -10.0)),
    ];
    r.broadcast(0.0, 0, b"hi", &positions);
    let got: Vec<NodeId> = drain(&mut r, 1.0).iter().map(|d| d.to).collect();
    assert_eq!(got, vec![1, 2]);
    let c = r.counters();
    assert_eq!(
        (
            c.total.sent,
            c.total.attempts,
            c.total.delivered,
            c.total.lost_range
        ),
        (1, 4, 2, 2)
    );
    assert_eq!(c.per_node[&3].lost_range, 1);
    assert_eq!(c.per_node[&0].sent, 1);
}

#[test]
fn nodes_absent_from_positions_receive_nothing_and_a_sender_without_position_reaches_no_one() {
    let mut r = radio(RadioConfig::default());
    r.broadcast(0.0, 0, b"x", &[(0, at(0.0)), (1, at(1.0))]);
    r.broadcast(0.0, 9, b"y", &[(0, at(0.0)), (1, at(1.0))]);
    let got: Vec<(NodeId, NodeId)> = drain(&mut r, 1.0).iter().map(|d| (d.from, d.to)).collect();
    assert_eq!(got, vec![(0, 1)]);
    assert_eq!(r.counters().total.attempts, 3);
    assert_eq!(r.counters().total.lost_range, 2);
}

#[test]
fn range_is_decided_at_send_time() {
    let mut r = radio(RadioConfig {
        latency: Latency::Fixed { s: 0.5 },
        ..RadioConfig::default()
    });
    r.broadcast(0.0, 0, b"x", &[(0, at(0.0)), (1, at(2.0))]);
    // The receiver has since flown away; the frame was in range when sent.
    assert_eq!(drain(&mut r, 1.0).len(), 1);
}

#[test]
fn loss_band_rises_linearly_towards_the_edge() {
    let config = RadioConfig {
        range: 4.0,
        loss_band: Some(LossBand { inner: 2.0 }),
        ..RadioConfig::default()
    };
    let mut r = radio(config);
    // Receivers at the inner radius (no band loss), the middle (1/2) and the edge (always lost).
    let positions = [(0, at(0.0)), (1, at(2.0)), (2, at(3.0)), (3, at(4.0))];
    let n = 4000;
    for i in 0..n {
        r.broadcast(f64::from(i), 0, b"x", &positions);
    }
    let c = r.counters();
    assert_eq!(c.per_node[&1].lost_range, 0);
    assert_eq!(c.per_node[&3].lost_range, u64::from(n as u32));
    let mid = c.per_node[&2].lost_range as f64 / f64::from(n);
    assert!((mid - 0.5).abs() < 0.04, "mid-band loss {mid}");
}

#[test]
fn fixed_latency_is_exact() {
    let mut r = radio(RadioConfig {
        latency: Latency::Fixed { s: 0.0125 },
        ..RadioConfig::default()
    });
    let d = numbered_link(&mut r, 100, 0.1);
    assert_eq!(d.len(), 100);
    for x in &d {
        assert_eq!(x.at, f64::from(index(x)) * 0.1 + 0.0125);
    }
}

#[test]
fn uniform_latency_stays_within_its_bounds_and_fills_them() {
    let (lo, hi) = (0.002, 0.010);
    let mut r = radio(RadioConfig {
        latency: Latency::Uniform { lo, hi },
        ..RadioConfig::default()
    });
    let d = numbered_link(&mut r, 5000, 1.0);
    let lat: Vec<f64> = d.iter().map(|x| x.at - f64::from(index(x))).collect();
    // Subtraction of the send time costs a few ulps.
    assert!(lat.iter().all(|&l| l >= lo - 1e-9 && l <= hi + 1e-9));
    let mean = lat.iter().sum::<f64>() / lat.len() as f64;
    assert!((mean - 0.006).abs() < 0.0002, "mean {mean}");
    assert!(lat.iter().cloned().fold(f64::INFINITY, f64::min) < lo + 0.0001);
    assert!(lat.iter().cloned().fold(0.0, f64::max) > hi - 0.0001);
}

#[test]
fn normal_latency_has_its_mean_and_is_never_negative() {
    let mut r = radio(RadioConfig {
        latency: Latency::Normal {
            mean: 0.010,
            std: 0.002,
        },
        ..RadioConfig::default()
    });
    let d = numbered_link(&mut r, 10_000, 1.0);
    let lat: Vec<f64> = d.iter().map(|x| x.at - f64::from(index(x))).collect();
    let n = lat.len() as f64;
    let mean = lat.iter().sum::<f64>() / n;
    let std = (lat.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt();
    // Standard error of the mean is 2e-5.
    assert!((mean - 0.010).abs() < 1e-4, "mean {mean}");
    assert!((std - 0.002).abs() < 1e-4, "std {std}");

    // A wide distribution: clipped at zero, never negative.
    let mut r = radio(RadioConfig {
        latency: Latency::Normal {
            mean: 0.001,
            std: 0.002,
        },
        ..RadioConfig::default()
    });
    let d = numbered_link(&mut r, 2000, 1.0);
    let lat: Vec<f64> = d.iter().map(|x| x.at - f64::from(index(x))).collect();
    assert!(lat.iter().all(|&l| l >= 0.0));
    assert!(lat.iter().filter(|&&l| l == 0.0).count() > 100);
}

#[test]
fn bernoulli_loss_rate_is_within_statistical_bounds() {
    let p = 0.2;
    let mut r = radio(RadioConfig {
        loss: Loss::Bernoulli { p },
        ..RadioConfig::default()
    });
    let n = 20_000;
    let d = numbered_link(&mut r, n, 0.01);
    let c = &r.counters().total;
    let lost = c.lost_random as f64;
    let sigma = (f64::from(n) * p * (1.0 - p)).sqrt();
    assert!((lost - f64::from(n) * p).abs() < 5.0 * sigma, "lost {lost}");
    assert_eq!(d.len() as u64 + c.lost_random, u64::from(n));
    assert_eq!(c.lost_burst, 0);
}

/// Lengths of the runs of consecutive missing indices in `0..n`.
fn loss_runs(d: &[Delivery], n: u32) -> Vec<u32> {
    let mut got = vec![false; n as usize];
    for x in d {
        got[index(x) as usize] = true;
    }
    let mut runs = Vec::new();
    let mut run = 0;
    for ok in got {
        if ok {
            if run > 0 {
                runs.push(run);
            }
            run = 0;
        } else {
            run += 1;
        }
    }
    if run > 0 {
        runs.push(run);
    }
    runs
}

#[test]
fn gilbert_elliott_loses_in_bursts_of_mean_length_one_over_p_bad_to_good() {
    let (p_gb, p_bg) = (0.02, 0.25);
    let loss = Loss::GilbertElliott {
        p_good_to_bad: p_gb,
        p_bad_to_good: p_bg,
        loss_good: 0.0,
        loss_bad: 1.0,
    };
    let mut r = radio(RadioConfig {
        loss,
        ..RadioConfig::default()
    });
    let n = 100_000;
    let d = numbered_link(&mut r, n, 0.01);
    let runs = loss_runs(&d, n);
    let mean_burst = f64::from(runs.iter().sum::<u32>()) / runs.len() as f64;
    // About 1600 bursts, geometric with mean 4 and std 3.5: standard error about 0.09.
    assert!(
        (mean_burst - 1.0 / p_bg).abs() < 0.4,
        "mean burst {mean_burst}"
    );
    let c = &r.counters().total;
    let rate = c.lost_burst as f64 / f64::from(n);
    let stationary = p_gb / (p_gb + p_bg);
    assert!((rate - stationary).abs() < 0.015, "loss rate {rate}");
    assert_eq!(c.lost_random, 0);

    // Bernoulli loss at the same rate has mean runs of 1 / (1 - p), about 1.08.
    let mut r = radio(RadioConfig {
        loss: Loss::Bernoulli { p: stationary },
        ..RadioConfig::default()
    });
    let d = numbered_link(&mut r, n, 0.01);
    let runs = loss_runs(&d, n);
    let mean_run = f64::from(runs.iter().sum::<u32>()) / runs.len() as f64;
    assert!(mean_run < 1.2, "bernoulli mean run {mean_run}");
}

#[test]
fn gilbert_elliott_state_is_per_directed_link() {
    // Always bad after the first frame and lossless when good: each link loses everything from
    // its own second frame on, independently of other links' traffic.
    let loss = Loss::GilbertElliott {
        p_good_to_bad: 1.0,
        p_bad_to_good: 0.0,
        loss_good: 0.0,
        loss_bad: 1.0,
    };
    let mut r = radio(RadioConfig {
        loss,
        ..RadioConfig::default()
    });
    let positions = [(0, at(0.0)), (1, at(1.0))];
    r.broadcast(0.0, 0, b"a", &positions);
    r.broadcast(0.1, 1, b"b", &positions);
    r.broadcast(0.2, 0, b"c", &positions);
    let got: Vec<Vec<u8>> = drain(&mut r, 1.0)
        .iter()
        .map(|d| d.bytes.to_vec())
        .collect();
    assert_eq!(got, vec![b"a".to_vec(), b"b".to_vec()]);
    assert_eq!(r.counters().total.lost_burst, 1);
}

#[test]
fn duplication_delivers_a_second_copy() {
    let mut r = radio(RadioConfig {
        duplication: 1.0,
        ..RadioConfig::default()
    });
    let d = numbered_link(&mut r, 10, 1.0);
    assert_eq!(d.len(), 20);
    let c = &r.counters().total;
    assert_eq!((c.attempts, c.duplicated, c.delivered), (10, 10, 20));
    assert!(c.is_balanced());
}

#[test]
fn partition_and_heal_from_the_timeline() {
    let faults = vec![
        FaultEvent {
            at: 1.0,
            fault: Fault::Partition {
                groups: vec![vec![0, 1]],
            },
        },
        FaultEvent {
            at: 2.0,
            fault: Fault::Heal,
        },
    ];
    let mut r = Radio::new(RadioConfig::default(), faults, 1).expect("valid");
    let positions = [(0, at(0.0)), (1, at(1.0)), (2, at(2.0)), (3, at(2.5))];
    let mut heard = Vec::new();
    for t in [0.5, 1.0, 1.5, 2.0] {
        r.broadcast(t, 0, b"x", &positions);
        r.broadcast(t, 2, b"y", &positions);
        heard.push(
            drain(&mut r, t + 0.1)
                .iter()
                .map(|d| (d.from, d.to))
                .collect::<Vec<_>>(),
        );
    }
    let all = vec![(0, 1), (0, 2), (0, 3), (2, 0), (2, 1), (2, 3)];
    // Unlisted 2 and 3 form a group of their own.
    let split = vec![(0, 1), (2, 3)];
    assert_eq!(heard, vec![all.clone(), split.clone(), split, all]);
    assert_eq!(r.counters().total.lost_partition, 8);
}

#[test]
fn one_way_partition_mutes_a_group_beyond_itself_but_lets_it_hear() {
    let faults = vec![
        FaultEvent {
            at: 1.0,
            fault: Fault::OneWayPartition {
                groups: vec![vec![0, 1]],
            },
        },
        FaultEvent {
            at: 2.0,
            fault: Fault::Heal,
        },
    ];
    let mut r = Radio::new(RadioConfig::default(), faults, 1).expect("valid");
    let positions = [(0, at(0.0)), (1, at(1.0)), (2, at(2.0)), (3, at(2.5))];
    let mut heard = Vec::new();
    for t in [0.5, 1.0, 1.5, 2.0] {
        r.broadcast(t, 0, b"x", &positions);
        r.broadcast(t, 2, b"y", &positions);
        heard.push(
            drain(&mut r, t + 0.1)
                .iter()
                .map(|d| (d.from, d.to))
                .collect::<Vec<_>>(),
        );
    }
    let all = vec![(0, 1), (0, 2), (0, 3), (2, 0), (2, 1), (2, 3)];
    // 0 reaches only 1; 2, outside the group, still reaches 0 and 1.
    let one_way = vec![(0, 1), (2, 0), (2, 1), (2, 3)];
    assert_eq!(heard, vec![all.clone(), one_way.clone(), one_way, all]);
    assert_eq!(r.counters().total.lost_partition, 4);
}

#[test]
fn one_way_and_two_way_partitions_apply_together_until_healed() {
    let mut r = radio(RadioConfig::default());
    let positions = [(0, at(0.0)), (1, at(1.0)), (2, at(2.0))];
    r.set_partition(vec![vec![0, 1]]);
    r.apply_fault(&Fault::OneWayPartition {
        groups: vec![vec![1]],
    });
    let talks: Vec<(NodeId, NodeId)> = [(0, 1), (1, 0), (0, 2), (2, 1)]
        .into_iter()
        .filter(|&(a, b)| r.can_talk(a, b))
        .collect();
    assert_eq!(talks, vec![(0, 1)]);
    for from in 0..3 {
        r.broadcast(0.0, from, b"x", &positions);
    }
    let got: Vec<(NodeId, NodeId)> = drain(&mut r, 1.0).iter().map(|d| (d.from, d.to)).collect();
    assert_eq!(got, vec![(0, 1)]);
    r.heal();
    assert!(r.can_talk(1, 2) && r.can_talk(2, 0));
}

#[test]
fn a_latency_fault_applies_to_the_frames_sent_after_it() {
    let faults = vec![FaultEvent {
        at: 1.0,
        fault: Fault::Latency {
            latency: Latency::Fixed { s: 0.5 },
        },
    }];
    let config = RadioConfig {
        latency: Latency::Fixed { s: 0.25 },
        ..RadioConfig::default()
    };
    let mut r = Radio::new(config, faults, 1).expect("valid");
    let positions = [(0, at(0.0)), (1, at(1.0))];
    for t in [0.0, 0.875, 1.0, 1.5] {
        r.broadcast(t, 0, b"x", &positions);
    }
    let arrivals: Vec<f64> = drain(&mut r, 10.0).iter().map(|d| d.at).collect();
    // The frame sent at 0.875 is on its way when the fault applies: it keeps its latency.
    assert_eq!(arrivals, vec![0.25, 1.125, 1.5, 2.0]);
    assert_eq!(r.latency(), &Latency::Fixed { s: 0.5 });
    assert_eq!(r.config().latency, Latency::Fixed { s: 0.25 });
}

#[test]
fn partition_and_heal_live() {
    let mut r = radio(RadioConfig::default());
    let positions = [(0, at(0.0)), (1, at(1.0)), (2, at(2.0))];
    r.set_partition(vec![vec![0], vec![1], vec![2]]);
    assert!(!r.can_talk(0, 1));
    r.broadcast(0.0, 0, b"x", &positions);
    assert!(drain(&mut r, 1.0).is_empty());
    r.heal();
    assert!(r.can_talk(0, 1));
    r.broadcast(1.0, 0, b"x", &positions);
    assert_eq!(drain(&mut r, 2.0).len(), 2);
    assert_eq!(r.counters().total.lost_partition, 2);
}

#[test]
fn crash_and_restart_from_the_timeline_take_effect_at_their_times() {
    let faults = vec![
        FaultEvent {
            at: 2.0,
            fault: Fault::Restart { node: 1 },
        },
        FaultEvent {
            at: 1.0,
            fault: Fault::Crash { node: 1 },
        },
    ];
    let mut r = Radio::new(
        RadioConfig {
            latency: Latency::Fixed { s: 0.1 },
            ..RadioConfig::default()
        },
        faults,
        1,
    )
    .expect("valid");
    let positions = [(0, at(0.0)), (1, at(1.0))];
    // Sent before the crash, arriving before it: delivered, even when polled long after.
    r.broadcast(0.5, 0, b"a", &positions);
    // Sent before the crash, arriving after it: lost.
    r.broadcast(0.95, 0, b"b", &positions);
    // Sent by a crashed node and to a crashed node: lost.
    r.broadcast(1.5, 1, b"c", &positions);
    r.broadcast(1.5, 0, b"d", &positions);
    assert!(r.is_crashed(1));
    // Sent to a crashed node, arriving after its restart: still lost.
    r.broadcast(1.95, 0, b"e", &positions);
    r.broadcast(2.5, 1, b"f", &positions);
    let got: Vec<(f64, Vec<u8>)> = drain(&mut r, 10.0)
        .iter()
        .map(|d| (d.at, d.bytes.to_vec()))
        .collect();
    assert!(!r.is_crashed(1));
    assert_eq!(got, vec![(0.6, b"a".to_vec()), (2.6, b"f".to_vec())]);
    let c = r.counters();
    assert_eq!(c.total.lost_crashed, 4);
    assert_eq!(c.per_node[&1].lost_crashed, 3);
    assert_eq!(c.per_node[&0].lost_crashed, 1);
    assert!(c.total.is_balanced());
}

#[test]
fn a_frame_outliving_a_crash_and_restart_of_its_receiver_is_delivered() {
    let faults = vec![
        FaultEvent {
            at: 0.1,
            fault: Fault::Crash { node: 1 },
        },
        FaultEvent {
            at: 0.2,
            fault: Fault::Restart { node: 1 },
        },
        FaultEvent {
            at: 0.6,
            fault: Fault::Crash { node: 1 },
        },
    ];
    let mut r = Radio::new(
        RadioConfig {
            latency: Latency::Fixed { s: 0.5 },
            ..RadioConfig::default()
        },
        faults,
        1,
    )
    .expect("valid");
    let positions = [(0, at(0.0)), (1, at(1.0))];
    r.broadcast(0.0, 0, b"a", &positions);
    r.broadcast(0.3, 0, b"b", &positions);
    // Polled after the second crash: "a" arrived at 0.5 between restart and crash, "b" at 0.8.
    let got: Vec<f64> = drain(&mut r, 2.0).iter().map(|d| d.at).collect();
    assert_eq!(got, vec![0.5]);
    assert_eq!(r.counters().total.lost_crashed, 1);
}

#[test]
fn a_live_crash_takes_effect_at_the_latest_time_passed_in() {
    let mut r = radio(RadioConfig {
        latency: Latency::Fixed { s: 0.5 },
        ..RadioConfig::default()
    });
    let positions = [(0, at(0.0)), (1, at(1.0))];
    r.broadcast(0.0, 0, b"a", &positions);
    r.broadcast(1.0, 0, b"b", &positions);
    r.crash(1);
    // "a" arrived at 0.5, before the crash at 1.0; "b" arrives at 1.5, after it.
    let got: Vec<f64> = drain(&mut r, 2.0).iter().map(|d| d.at).collect();
    assert_eq!(got, vec![0.5]);
    assert_eq!(r.counters().total.lost_crashed, 1);
}

#[test]
fn crash_and_restart_live() {
    let mut r = radio(RadioConfig::default());
    let positions = [(0, at(0.0)), (1, at(1.0))];
    r.crash(0);
    assert!(r.is_crashed(0));
    r.broadcast(0.0, 0, b"x", &positions);
    r.broadcast(0.0, 1, b"y", &positions);
    assert!(drain(&mut r, 1.0).is_empty());
    r.restart(0);
    r.broadcast(1.0, 1, b"y", &positions);
    assert_eq!(drain(&mut r, 2.0).len(), 1);
    assert_eq!(r.counters().total.lost_crashed, 2);
}

#[test]
fn loss_fault_replaces_the_loss_model() {
    let faults = vec![FaultEvent {
        at: 1.0,
        fault: Fault::Loss { p: 1.0 },
    }];
    let mut r = Radio::new(RadioConfig::default(), faults, 3).expect("valid");
    let positions = [(0, at(0.0)), (1, at(1.0))];
    r.broadcast(0.0, 0, b"x", &positions);
    r.broadcast(1.0, 0, b"x", &positions);
    assert_eq!(drain(&mut r, 2.0).len(), 1);
    assert_eq!(*r.loss(), Loss::Bernoulli { p: 1.0 });
    r.set_loss(0.0);
    r.broadcast(2.0, 0, b"x", &positions);
    assert_eq!(drain(&mut r, 3.0).len(), 1);
    r.set_loss(f64::NAN);
    assert_eq!(*r.loss(), Loss::Bernoulli { p: 0.0 });
    r.set_loss(7.0);
    assert_eq!(*r.loss(), Loss::Bernoulli { p: 1.0 });
}

#[test]
fn bandwidth_spaces_back_to_back_frames_and_drops_on_overflow() {
    // 100 bytes at 8000 bit/s: 0.1 s on the link each.
    let config = RadioConfig {
        bandwidth_bps: Some(8000.0),
        queue_limit: 3,
        latency: Latency::Fixed { s: 0.01 },
        ..RadioConfig::default()
    };
    let mut r = radio(config);
    let positions = [(0, at(0.0)), (1, at(1.0)), (2, at(1.0))];
    let frame = [0u8; 100];
    for _ in 0..5 {
        r.broadcast(0.0, 0, &frame, &positions);
    }
    let d = drain(&mut r, 1.0);
    let to1: Vec<f64> = d.iter().filter(|x| x.to == 1).map(|x| x.at).collect();
    let to2: Vec<f64> = d.iter().filter(|x| x.to == 2).map(|x| x.at).collect();
    for times in [&to1, &to2] {
        assert_eq!(times.len(), 3);
        for (k, t) in times.iter().enumerate() {
            assert!(
                (t - (0.1 * (k as f64 + 1.0) + 0.01)).abs() < 1e-12,
                "{times:?}"
            );
        }
    }
    assert_eq!(r.counters().total.dropped_queue, 4);
    assert_eq!(r.counters().per_node[&1].dropped_queue, 2);

    // Once the queue has drained the link accepts again, immediately.
    r.broadcast(1.0, 0, &frame, &positions);
    let d = drain(&mut r, 2.0);
    assert_eq!(d.len(), 2);
    assert!((d[0].at - 1.11).abs() < 1e-12);

    // Half-way through the queue, one slot has freed.
    for _ in 0..3 {
        r.broadcast(3.0, 0, &frame, &positions);
    }
    r.broadcast(3.15, 0, &frame, &positions);
    r.broadcast(3.15, 0, &frame, &positions);
    let to1: Vec<f64> = drain(&mut r, 5.0)
        .iter()
        .filter(|x| x.to == 1)
        .map(|x| x.at)
        .collect();
    assert_eq!(to1.len(), 4);
    assert!((to1[3] - 3.41).abs() < 1e-12, "{to1:?}");
    assert_eq!(r.counters().total.dropped_queue, 6);
}

fn scenario(seed: u64) -> Vec<Delivery> {
    let config = RadioConfig {
        latency: Latency::Normal {
            mean: 0.01,
            std: 0.005,
        },
        loss: Loss::Bernoulli { p: 0.3 },
        duplication: 0.1,
        ..RadioConfig::default()
    };
    let mut r = Radio::new(config, Vec::new(), seed).expect("valid");
    let positions: Vec<(NodeId, Vector3<f64>)> =
        (0..6).map(|i| (i, at(f64::from(i) * 0.7))).collect();
    let mut out = Vec::new();
    for step in 0..200 {
        let now = f64::from(step) * 0.005;
        r.broadcast(now, step % 6, &step.to_le_bytes(), &positions);
        out.extend(std::iter::from_fn(|| r.poll_delivery(now)));
    }
    out.extend(drain(&mut r, f64::INFINITY));
    out
}

#[test]
fn same_seed_same_deliveries_different_seed_different() {
    let a = scenario(42);
    assert!(!a.is_empty());
    assert_eq!(a, scenario(42));
    assert_ne!(a, scenario(43));
}

#[test]
fn position_order_does_not_change_the_outcome() {
    let config = RadioConfig {
        latency: Latency::Uniform { lo: 0.0, hi: 0.01 },
        loss: Loss::Bernoulli { p: 0.5 },
        ..RadioConfig::default()
    };
    let positions: Vec<(NodeId, Vector3<f64>)> =
        (0..5).map(|i| (i, at(f64::from(i) * 0.5))).collect();
    let mut reversed = positions.clone();
    reversed.reverse();
    let run = |p: &[(NodeId, Vector3<f64>)]| {
        let mut r = Radio::new(config.clone(), Vec::new(), 5).expect("valid");
        for k in 0..50 {
            r.broadcast(f64::from(k) * 0.01, k % 5, b"x", p);
        }
        drain(&mut r, f64::INFINITY)
    };
    assert_eq!(run(&positions), run(&reversed));
}

#[test]
fn deliveries_come_out_in_time_order_with_jitter_reordering() {
    let mut r = radio(RadioConfig {
        latency: Latency::Uniform { lo: 0.0, hi: 0.05 },
        ..RadioConfig::default()
    });
    let d = numbered_link(&mut r, 1000, 0.001);
    assert!(d.windows(2).all(|w| w[0].at <= w[1].at));
    // Jitter larger than the send interval reorders the link.
    assert!(d.windows(2).any(|w| index(&w[0]) > index(&w[1])));
    assert_eq!(r.next_delivery_time(), None);
}

#[test]
fn next_delivery_time_and_poll_respect_now() {
    let mut r = radio(RadioConfig {
        latency: Latency::Fixed { s: 0.25 },
        ..RadioConfig::default()
    });
    r.broadcast(1.0, 0, b"x", &[(0, at(0.0)), (1, at(1.0))]);
    assert_eq!(r.next_delivery_time(), Some(1.25));
    assert_eq!(r.poll_delivery(1.2), None);
    assert_eq!(r.counters().total.in_flight, 1);
    let d = r.poll_delivery(1.25).expect("due");
    assert_eq!((d.at, d.from, d.to, &*d.bytes), (1.25, 0, 1, b"x" as &[u8]));
    assert_eq!(r.counters().total.in_flight, 0);
}

#[test]
fn non_finite_time_is_rejected_and_counted() {
    let mut r = radio(RadioConfig::default());
    r.broadcast(f64::NAN, 0, b"x", &[(0, at(0.0)), (1, at(1.0))]);
    assert_eq!(r.counters().total.rejected, 1);
    assert_eq!(r.counters().total.sent, 0);
    assert_eq!(r.in_flight(), 0);
}

#[test]
fn invalid_inputs_to_new_name_their_key() {
    let bad = RadioConfig {
        loss: Loss::Bernoulli { p: -0.5 },
        ..RadioConfig::default()
    };
    assert_eq!(
        Radio::new(bad, Vec::new(), 0)
            .err()
            .map(|e| e.key().to_owned()),
        Some("radio.loss.p".into())
    );
    let faults = vec![FaultEvent {
        at: 0.0,
        fault: Fault::Loss { p: 2.0 },
    }];
    assert_eq!(
        Radio::new(RadioConfig::default(), faults, 0)
            .err()
            .map(|e| e.key().to_owned()),
        Some("faults[0].p".into())
    );
}

#[test]
fn counters_serialize_with_totals_and_per_node() {
    let mut r = radio(RadioConfig::default());
    r.broadcast(0.0, 0, b"x", &[(0, at(0.0)), (1, at(1.0))]);
    let _ = drain(&mut r, 1.0);
    let text = toml::to_string(r.counters()).expect("serializable");
    assert!(text.contains("delivered = 1"), "{text}");
    assert!(text.contains("[per_node.1]"), "{text}");
}

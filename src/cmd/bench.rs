//! `swarm bench`: in-process medians of the hot paths.

use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::Instant;

/// Median wall time of `f` in microseconds over `reps` timed calls after a warm-up.
/// Medians, not means: the machine is shared and noisy.
pub fn median_us(reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..reps.div_ceil(10).max(3) {
        f();
    }
    let mut samples: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

pub fn run(json: bool) -> anyhow::Result<()> {
    let mut out: BTreeMap<String, f64> = BTreeMap::new();
    out.insert("noop_us".into(), median_us(100, || {
        black_box(0);
    }));
    if json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        for (k, v) in &out {
            println!("{k:<32} {v:>10.2}");
        }
    }
    Ok(())
}

//! Agreement of the maximum-volume inscribed ellipsoid with an independent solver:
//! CVXPY with Clarabel (`tests/oracles/mvie_cvxpy.py`) on seeded random polytopes in
//! 4D and 3D with 8 to 64 faces.
//!
//! The interpreter is `SWARM_ORACLE_PYTHON`, by default `<workspace>/.venv/bin/python`
//! as created by `scripts/setup-test-venv.sh`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use geom::HPolytope;
use nalgebra::SVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use regions::mvie::{MvieWorkspace, mvie};
use serde_json::{Value, json};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn oracle_python() -> PathBuf {
    let python = std::env::var_os("SWARM_ORACLE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    assert!(
        python.exists(),
        "oracle interpreter {} not found: run scripts/setup-test-venv.sh (or set \
         SWARM_ORACLE_PYTHON to a Python with tests/oracles/requirements.txt installed)",
        python.display()
    );
    python
}

fn unit_normal<const D: usize>(rng: &mut ChaCha8Rng) -> SVector<f64, D> {
    loop {
        // Box-Muller normals give a uniform direction.
        let v = SVector::<f64, D>::from_fn(|_, _| {
            let u: f64 = 1.0 - rng.random::<f64>();
            let w: f64 = rng.random();
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * w).cos()
        });
        if v.norm() > 1e-3 {
            return v.normalize();
        }
    }
}

/// A random bounded polytope around a random centre: axis faces at random distances
/// (bounding it) and random planes at 0.3 to 2 from the centre, in random units.
fn random_polytope<const D: usize>(rng: &mut ChaCha8Rng, n_faces: usize) -> HPolytope<D> {
    let scale = 10f64.powf(rng.random_range(-1.0..1.0));
    let centre = SVector::<f64, D>::from_fn(|_, _| rng.random_range(-5.0..5.0));
    let mut rows = Vec::with_capacity(n_faces);
    for k in 0..D {
        for sign in [1.0, -1.0] {
            let mut e = SVector::<f64, D>::zeros();
            e[k] = sign;
            rows.push((e, e.dot(&centre) + scale * rng.random_range(1.0..3.0)));
        }
    }
    while rows.len() < n_faces {
        let a = unit_normal::<D>(rng);
        rows.push((a, a.dot(&centre) + scale * rng.random_range(0.3..2.0)));
    }
    HPolytope::from_rows(rows).unwrap()
}

fn run_oracle(polytopes: &[Value]) -> Vec<Value> {
    let script = workspace_root().join("tests/oracles/mvie_cvxpy.py");
    let mut child = Command::new(oracle_python())
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("oracle interpreter starts");
    let input = serde_json::to_vec(polytopes).unwrap();
    child.stdin.take().unwrap().write_all(&input).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "oracle failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<Vec<Value>>(&out.stdout).expect("oracle prints a JSON list")
}

fn as_json<const D: usize>(p: &HPolytope<D>) -> Value {
    let (a, b) = p.to_rows();
    json!({ "A": a, "b": b })
}

#[test]
fn log_det_agrees_with_cvxpy_on_random_polytopes() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x00AC_1E00);
    let p4: Vec<HPolytope<4>> = (0..30)
        .map(|i| {
            let n = 8 + (i * 56) / 29;
            random_polytope::<4>(&mut rng, n)
        })
        .collect();
    let p3: Vec<HPolytope<3>> = [8, 12, 20, 32, 48, 64]
        .iter()
        .map(|&n| random_polytope::<3>(&mut rng, n))
        .collect();
    let input: Vec<Value> = p4
        .iter()
        .map(as_json)
        .chain(p3.iter().map(as_json))
        .collect();
    let reference = run_oracle(&input);
    assert_eq!(reference.len(), input.len());

    let ours: Vec<(f64, usize)> = {
        let mut ws4 = MvieWorkspace::new();
        let mut ws3 = MvieWorkspace::new();
        let r4 = p4
            .iter()
            .map(|p| mvie(p, &mut ws4, None).map(|m| (m.log_det, p.len())));
        let r3 = p3
            .iter()
            .map(|p| mvie(p, &mut ws3, None).map(|m| (m.log_det, p.len())));
        r4.chain(r3)
            .collect::<Result<_, _>>()
            .expect("every random polytope has an MVIE")
    };
    for (i, ((log_det, faces), r)) in ours.iter().zip(&reference).enumerate() {
        assert_eq!(r["status"], "optimal", "oracle status on polytope {i}: {r}");
        let expected = r["log_det"].as_f64().expect("oracle log det");
        let tol = 1e-6 * expected.abs().max(1.0);
        assert!(
            (log_det - expected).abs() <= tol,
            "polytope {i} ({faces} faces): log det {log_det} vs cvxpy {expected} (diff {:e})",
            (log_det - expected).abs()
        );
    }
}

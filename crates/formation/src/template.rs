//! Template formations (thesis 2-1-1): robot slots, the vertices of their convex hull,
//! the centre of rotation, the minimum inter-agent distance `d_0` and the preference
//! cost `c_ft`; the thesis's defaults (5-1-1, Appendix B), generated templates for the
//! team sizes that only uneven splits produce, and loading from TOML.

use nalgebra::{Matrix3, SymmetricEigen, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::{FormationError, MAX_TEAM_SIZE, TomlError};

/// Cost `c_ft` added per rank of preference to the defaults (first preference 0, second
/// 1, third 2). One unit equals, at the thesis's weights, shrinking the scale by 1 or
/// moving the formation 1.41 m off the reference, so a team changes shape only when
/// the preferred one is seriously cramped.
pub const PREFERENCE_STEP: f64 = 1.0;

/// One template formation `f_t`. Coordinates are relative to the centre of rotation
/// `c_ft`, in metres at scale 1; the template frame's `x` axis is the formation's
/// forward direction at yaw 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    name: String,
    slots: Vec<Vector3<f64>>,
    vertices: Vec<Vector3<f64>>,
    min_distance: f64,
    cost: f64,
}

impl Template {
    /// Builds and checks a template.
    ///
    /// * `vertices`: points whose convex hull contains every slot (the vertex
    ///   representation of 2-1-1); `None` computes them (the hull's corners for planar
    ///   templates, else all slots). Given vertices are checked to contain the slots.
    /// * `centre`: the centre of rotation in the same frame as `slots`; `None` is the
    ///   centroid of the slots.
    /// * `min_distance`: `d_0`; `None` is the smallest distance between two slots. A
    ///   given value may be smaller (conservative) but not larger than that distance.
    pub fn new(
        name: impl Into<String>,
        slots: Vec<Vector3<f64>>,
        vertices: Option<Vec<Vector3<f64>>>,
        centre: Option<Vector3<f64>>,
        min_distance: Option<f64>,
        cost: f64,
    ) -> Result<Self, FormationError> {
        let name = name.into();
        let path = format!("template {name}");
        Self::build(&path, name, slots, vertices, centre, min_distance, cost)
    }

    fn build(
        path: &str,
        name: String,
        mut slots: Vec<Vector3<f64>>,
        vertices: Option<Vec<Vector3<f64>>>,
        centre: Option<Vector3<f64>>,
        min_distance: Option<f64>,
        cost: f64,
    ) -> Result<Self, FormationError> {
        let err = |key: &str, message: String| FormationError::Config {
            path: if key.is_empty() {
                path.to_string()
            } else {
                format!("{path}.{key}")
            },
            message,
        };
        if name.trim().is_empty() {
            return Err(err("name", "must not be empty".into()));
        }
        if slots.is_empty() || slots.len() > MAX_TEAM_SIZE {
            return Err(err(
                "slots",
                format!("needs 1 to {MAX_TEAM_SIZE} slots, got {}", slots.len()),
            ));
        }
        for (i, p) in slots.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(err(
                    &format!("slots[{i}]"),
                    format!("not finite: {:?}", p.as_slice()),
                ));
            }
        }
        if !cost.is_finite() {
            return Err(err("cost", format!("not finite: {cost}")));
        }
        let centre = match centre {
            Some(c) if !c.iter().all(|v| v.is_finite()) => {
                return Err(err("centre", format!("not finite: {:?}", c.as_slice())));
            }
            Some(c) => c,
            None => slots.iter().sum::<Vector3<f64>>() / slots.len() as f64,
        };
        for p in &mut slots {
            *p -= centre;
        }
        let mut closest = f64::INFINITY;
        for i in 0..slots.len() {
            for k in i + 1..slots.len() {
                let d = (slots[i] - slots[k]).norm();
                if d < closest {
                    closest = d;
                }
                if d <= 1e-9 {
                    return Err(err("slots", format!("slots {i} and {k} coincide")));
                }
            }
        }
        let min_distance = match (slots.len(), min_distance) {
            (1, Some(d)) if !(d.is_finite() && d >= 0.0) => {
                return Err(err(
                    "min_distance",
                    format!("must be finite and >= 0, got {d}"),
                ));
            }
            (1, d) => d.unwrap_or(0.0),
            (_, None) => closest,
            (_, Some(d)) if !(d.is_finite() && d > 0.0) => {
                return Err(err(
                    "min_distance",
                    format!("must be finite and > 0, got {d}"),
                ));
            }
            (_, Some(d)) if d > closest * (1.0 + 1e-9) => {
                return Err(err(
                    "min_distance",
                    format!(
                        "{d} exceeds the smallest slot distance {closest}: the clearance (4-18) would not hold"
                    ),
                ));
            }
            (_, Some(d)) => d,
        };
        let vertices = match vertices {
            None => hull_vertices(&slots),
            Some(mut v) => {
                if v.is_empty() {
                    return Err(err(
                        "vertices",
                        "must not be empty (omit the key to compute them)".into(),
                    ));
                }
                for (i, p) in v.iter_mut().enumerate() {
                    if !p.iter().all(|x| x.is_finite()) {
                        return Err(err(
                            &format!("vertices[{i}]"),
                            format!("not finite: {:?}", p.as_slice()),
                        ));
                    }
                    *p -= centre;
                }
                let extent = slots
                    .iter()
                    .chain(v.iter())
                    .map(|p| p.norm())
                    .fold(1.0, f64::max);
                for (i, p) in slots.iter().enumerate() {
                    if !hull_contains(&v, p, 1e-9 * extent) {
                        return Err(err(
                            "vertices",
                            format!(
                                "slot {i} at {:?} lies outside the convex hull of the vertices",
                                (p + centre).as_slice()
                            ),
                        ));
                    }
                }
                v
            }
        };
        Ok(Self {
            name,
            slots,
            vertices,
            min_distance,
            cost,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of robots `n_k` the template is for.
    pub fn size(&self) -> usize {
        self.slots.len()
    }

    /// Robot positions `r_ft,j` relative to the centre of rotation.
    pub fn slots(&self) -> &[Vector3<f64>] {
        &self.slots
    }

    /// Vertices `f_j` relative to the centre of rotation; their hull contains the slots.
    pub fn vertices(&self) -> &[Vector3<f64>] {
        &self.vertices
    }

    /// `d_0`, the minimum inter-agent distance at scale 1 (0 for a single robot).
    pub fn min_distance(&self) -> f64 {
        self.min_distance
    }

    /// The preference cost `c_ft` of (4-19).
    pub fn cost(&self) -> f64 {
        self.cost
    }

    /// The same template with another preference cost.
    pub fn with_cost(mut self, cost: f64) -> Self {
        self.cost = cost;
        self
    }
}

/// Corners of the convex hull of planar point sets (all `z` equal); all points otherwise.
fn hull_vertices(points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let z0 = points[0].z;
    let planar = points.iter().all(|p| (p.z - z0).abs() <= 1e-12);
    if !planar || points.len() <= 2 {
        return points.to_vec();
    }
    let flat: Vec<Vector2<f64>> = points.iter().map(|p| p.xy()).collect();
    convex_hull_2d(&flat)
        .into_iter()
        .map(|q| Vector3::new(q.x, q.y, z0))
        .collect()
}

fn cross2(o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Andrew's monotone chain: the hull corners counter-clockwise, collinear points
/// dropped. Degenerate inputs give their extreme points (one or two).
fn convex_hull_2d(points: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let mut p = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup_by(|a, b| (*a - *b).norm() <= 1e-12);
    if p.len() <= 2 {
        return p;
    }
    let scale = p.iter().map(|q| q.norm()).fold(1.0, f64::max);
    let eps = 1e-12 * scale * scale;
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2
                && cross2(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= eps
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    if hull.len() < 2 {
        // All points collinear and the chain collapsed: keep the two extremes.
        return vec![p[0], p[p.len() - 1]];
    }
    hull
}

/// Whether `point` lies in the convex hull of `vertices` to within `tol` (a distance).
///
/// Works in the affine hull of the vertices (dimension 0 to 3, from the eigenvalues of
/// their scatter), by enumerating facets; used to validate configured templates, not in
/// the hot path.
pub fn hull_contains(vertices: &[Vector3<f64>], point: &Vector3<f64>, tol: f64) -> bool {
    let n = vertices.len() as f64;
    let c = vertices.iter().sum::<Vector3<f64>>() / n;
    let scatter: Matrix3<f64> = vertices.iter().map(|v| (v - c) * (v - c).transpose()).sum();
    let eig = SymmetricEigen::new(scatter);
    let max_ev = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let threshold = (1e-18 * max_ev).max(1e-24);
    let rank = order
        .iter()
        .filter(|&&k| eig.eigenvalues[k] > threshold)
        .count();
    let basis: Vec<Vector3<f64>> = order[..rank]
        .iter()
        .map(|&k| eig.eigenvectors.column(k).into_owned())
        .collect();
    // Distance of the point to the affine hull.
    let rel = point - c;
    let in_span: Vector3<f64> = basis.iter().map(|b| b * b.dot(&rel)).sum();
    if (rel - in_span).norm() > tol {
        return false;
    }
    match rank {
        0 => rel.norm() <= tol,
        1 => {
            let b = &basis[0];
            let (lo, hi) = vertices
                .iter()
                .map(|v| b.dot(&(v - c)))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                    (lo.min(x), hi.max(x))
                });
            let x = b.dot(&rel);
            x >= lo - tol && x <= hi + tol
        }
        2 => {
            let project =
                |v: &Vector3<f64>| Vector2::new(basis[0].dot(&(v - c)), basis[1].dot(&(v - c)));
            let flat: Vec<Vector2<f64>> = vertices.iter().map(project).collect();
            let hull = convex_hull_2d(&flat);
            let q = project(point);
            (0..hull.len()).all(|i| {
                let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
                let e = b - a;
                // Signed distance to the left of edge a->b (inside for a CCW hull).
                cross2(&a, &b, &q) / e.norm() >= -tol
            })
        }
        _ => {
            // Facet planes through triples of vertices with all vertices on one side.
            let m = vertices.len();
            let scale = vertices
                .iter()
                .map(|v| (v - c).norm())
                .fold(1e-12, f64::max);
            let mut any = false;
            for i in 0..m {
                for j in i + 1..m {
                    for k in j + 1..m {
                        let nrm = (vertices[j] - vertices[i]).cross(&(vertices[k] - vertices[i]));
                        let len = nrm.norm();
                        if len <= 1e-12 * scale * scale {
                            continue;
                        }
                        let nrm = nrm / len;
                        let off = nrm.dot(&vertices[i]);
                        let (mut above, mut below) = (false, false);
                        for v in vertices {
                            let s = nrm.dot(v) - off;
                            above |= s > 1e-12 * scale;
                            below |= s < -1e-12 * scale;
                        }
                        if above && below {
                            continue;
                        }
                        any = true;
                        let s = nrm.dot(point) - off;
                        if (below && s > tol) || (above && s < -tol) {
                            return false;
                        }
                    }
                }
            }
            any
        }
    }
}

// ---------------------------------------------------------------------------------
// Defaults

fn grid_slots(nx: usize, ny: usize, nz: usize) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for i in 0..nx {
            for j in 0..ny {
                out.push(Vector3::new(i as f64, j as f64, k as f64));
            }
        }
    }
    out
}

fn grid_template(nx: usize, ny: usize, nz: usize, rank: usize) -> Template {
    let slots = grid_slots(nx, ny, nz);
    let mut corners = Vec::new();
    for &k in &[0, nz - 1] {
        for &i in &[0, nx - 1] {
            for &j in &[0, ny - 1] {
                let v = Vector3::new(i as f64, j as f64, k as f64);
                if !corners.contains(&v) {
                    corners.push(v);
                }
            }
        }
    }
    builtin(&format!("{nx}x{ny}x{nz}"), slots, Some(corners), rank)
}

fn line_slots(n: usize) -> Vec<Vector3<f64>> {
    (0..n).map(|j| Vector3::new(0.0, j as f64, 0.0)).collect()
}

fn builtin(
    name: &str,
    slots: Vec<Vector3<f64>>,
    vertices: Option<Vec<Vector3<f64>>>,
    rank: usize,
) -> Template {
    // Invariant: the built-in slot sets are finite, distinct and at most 64 long, and
    // their given vertices are hull corners; the unit tests build every one of them.
    Template::new(
        name,
        slots,
        vertices,
        None,
        None,
        rank as f64 * PREFERENCE_STEP,
    )
    .expect("built-in template is valid")
}

/// The thesis's defaults for `n` robots, if it names any (5-1-1, Appendix B).
fn thesis_templates(n: usize) -> Option<Vec<Template>> {
    let s3 = 3f64.sqrt();
    Some(match n {
        1 => vec![builtin("point", vec![Vector3::zeros()], None, 0)],
        2 => vec![builtin("line", line_slots(2), None, 0)],
        3 => {
            let r = 1.0 / s3;
            let tri = (0..3)
                .map(|k| {
                    let a = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
                    Vector3::new(r * a.cos(), r * a.sin(), 0.0)
                })
                .collect();
            vec![
                builtin("triangle", tri, None, 0),
                builtin("line", line_slots(3), None, 1),
            ]
        }
        4 => {
            let square = vec![
                Vector3::new(0.5, 0.5, 0.0),
                Vector3::new(0.5, -0.5, 0.0),
                Vector3::new(-0.5, 0.5, 0.0),
                Vector3::new(-0.5, -0.5, 0.0),
            ];
            // Two equilateral triangles joined along the short diagonal: every
            // neighbour at distance 1, and 13 % narrower than the square across.
            let diamond = vec![
                Vector3::new(0.5 * s3, 0.0, 0.0),
                Vector3::new(0.0, 0.5, 0.0),
                Vector3::new(0.0, -0.5, 0.0),
                Vector3::new(-0.5 * s3, 0.0, 0.0),
            ];
            vec![
                builtin("square", square, None, 0),
                builtin("diamond", diamond, None, 1),
            ]
        }
        8 => vec![grid_template(2, 4, 1, 0), grid_template(2, 2, 2, 1)],
        16 => vec![
            grid_template(4, 4, 1, 0),
            grid_template(2, 8, 1, 1),
            grid_template(2, 4, 2, 2),
        ],
        _ => return None,
    })
}

/// A grid of `ceil(sqrt(n))` columns (across, `y`) and as many rows (`x`) as needed,
/// the last row centred.
fn generated_grid(n: usize) -> Vec<Vector3<f64>> {
    let cols = (1..=n).find(|c| c * c >= n).unwrap_or(n);
    let mut out = Vec::with_capacity(n);
    let mut row = 0;
    while out.len() < n {
        let count = cols.min(n - out.len());
        let offset = (cols - count) as f64 / 2.0;
        for j in 0..count {
            out.push(Vector3::new(-(row as f64), offset + j as f64, 0.0));
        }
        row += 1;
    }
    out
}

/// A planar disc: a regular polygon of side 1 up to six robots, else the `n` points of
/// the unit triangular lattice nearest the origin (ties by angle).
fn generated_disc(n: usize) -> Vec<Vector3<f64>> {
    if n <= 6 {
        let radius = 1.0 / (2.0 * (std::f64::consts::PI / n as f64).sin());
        return (0..n)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                Vector3::new(radius * a.cos(), radius * a.sin(), 0.0)
            })
            .collect();
    }
    let reach = 6i64;
    let mut lattice: Vec<(i64, f64, Vector3<f64>)> = Vec::new();
    let h = 3f64.sqrt() / 2.0;
    for a in -reach..=reach {
        for b in -reach..=reach {
            // |a e1 + b e2|^2 = a^2 + ab + b^2 for the triangular lattice: exact order.
            let norm2 = a * a + a * b + b * b;
            let p = Vector3::new(a as f64 + 0.5 * b as f64, h * b as f64, 0.0);
            lattice.push((norm2, p.y.atan2(p.x), p));
        }
    }
    lattice.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
    lattice.into_iter().take(n).map(|(_, _, p)| p).collect()
}

/// Templates generated for a size the thesis does not name: grid (first preference),
/// disc, line; a single robot is a point. Identical shapes are listed once.
fn generated_templates(n: usize) -> Vec<Template> {
    let candidates = [
        ("grid", generated_grid(n)),
        ("disc", generated_disc(n)),
        ("line", line_slots(n)),
    ];
    let mut out: Vec<Template> = Vec::new();
    for (name, slots) in candidates {
        let t = builtin(name, slots, None, out.len());
        let same = out.iter().any(|o| same_shape(o.slots(), t.slots()));
        if !same {
            out.push(t);
        }
    }
    out
}

fn same_shape(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> bool {
    let key = |p: &Vector3<f64>, q: &Vector3<f64>| {
        p.x.total_cmp(&q.x)
            .then(p.y.total_cmp(&q.y))
            .then(p.z.total_cmp(&q.z))
    };
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(key);
    b.sort_by(key);
    a.len() == b.len() && a.iter().zip(&b).all(|(p, q)| (p - q).norm() <= 1e-9)
}

// ---------------------------------------------------------------------------------
// Library and configuration

/// Templates by team size, `1..=MAX_TEAM_SIZE`.
#[derive(Debug, Clone, PartialEq)]
pub struct TemplateLibrary {
    by_size: Vec<Vec<Template>>,
}

impl Default for TemplateLibrary {
    fn default() -> Self {
        Self::thesis_defaults()
    }
}

impl TemplateLibrary {
    /// The thesis's defaults (2: line; 3: triangle, line; 4: square, diamond; 8: 2x4x1,
    /// 2x2x2; 16: 4x4x1, 2x8x1, 2x4x2) and generated templates for every other size.
    pub fn thesis_defaults() -> Self {
        let by_size = (0..=MAX_TEAM_SIZE)
            .map(|n| match n {
                0 => Vec::new(),
                n => thesis_templates(n).unwrap_or_else(|| generated_templates(n)),
            })
            .collect();
        Self { by_size }
    }

    /// The defaults, with every team size that `toml` lists replaced by its templates
    /// (in file order). See `configs/templates.toml` for the format.
    pub fn from_toml_str(toml: &str) -> Result<Self, FormationError> {
        let file = TemplatesFile::from_toml_str(toml)?;
        let mut lib = Self::thesis_defaults();
        lib.apply(&file)?;
        Ok(lib)
    }

    /// Replaces the sizes that `file` lists.
    pub fn apply(&mut self, file: &TemplatesFile) -> Result<(), FormationError> {
        let templates = file.build()?;
        let mut replaced = [false; MAX_TEAM_SIZE + 1];
        for t in templates {
            let n = t.size();
            if !replaced[n] {
                self.by_size[n].clear();
                replaced[n] = true;
            }
            self.by_size[n].push(t);
        }
        Ok(())
    }

    /// The templates for a team of `n`, in preference order.
    pub fn for_size(&self, n: usize) -> Result<&[Template], FormationError> {
        match self.by_size.get(n) {
            Some(v) if !v.is_empty() => Ok(v),
            _ => Err(FormationError::NoTemplates(n)),
        }
    }

    /// The template called `name` for a team of `n`.
    pub fn find(&self, n: usize, name: &str) -> Option<&Template> {
        self.by_size.get(n)?.iter().find(|t| t.name() == name)
    }
}

/// One `[[template]]` table of a templates TOML file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplateConfig {
    pub name: String,
    /// Robot positions `r_ft,j`; the team size is their number.
    pub slots: Vec<[f64; 3]>,
    /// Hull vertices `f_j`; computed when omitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertices: Option<Vec<[f64; 3]>>,
    /// Centre of rotation `c_ft`; the centroid of the slots when omitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centre: Option<[f64; 3]>,
    /// `d_0`; the smallest slot distance when omitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_distance: Option<f64>,
    /// Preference cost `c_ft` (4-19).
    #[serde(default)]
    pub cost: f64,
}

impl TemplateConfig {
    /// Checks and builds; errors name `path` (e.g. `template[2].slots[1]`).
    pub fn build(&self, path: &str) -> Result<Template, FormationError> {
        let v3 = |p: &[f64; 3]| Vector3::new(p[0], p[1], p[2]);
        if self.slots.len() > MAX_TEAM_SIZE {
            return Err(FormationError::Config {
                path: format!("{path}.slots"),
                message: format!("at most {MAX_TEAM_SIZE} slots, got {}", self.slots.len()),
            });
        }
        Template::build(
            path,
            self.name.clone(),
            self.slots.iter().map(v3).collect(),
            self.vertices.as_ref().map(|v| v.iter().map(v3).collect()),
            self.centre.as_ref().map(v3),
            self.min_distance,
            self.cost,
        )
    }
}

/// A templates TOML file: a list of `[[template]]` tables.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemplatesFile {
    #[serde(default)]
    pub template: Vec<TemplateConfig>,
}

impl TemplatesFile {
    /// Parses a templates TOML document (not yet validated: see [`Self::build`]).
    pub fn from_toml_str(toml: &str) -> Result<Self, FormationError> {
        toml::from_str(toml).map_err(|e| FormationError::Toml(TomlError::from(e)))
    }

    /// Validates every entry (names unique per size) and builds the templates.
    pub fn build(&self) -> Result<Vec<Template>, FormationError> {
        let mut out: Vec<Template> = Vec::with_capacity(self.template.len());
        for (i, cfg) in self.template.iter().enumerate() {
            let t = cfg.build(&format!("template[{i}]"))?;
            if out
                .iter()
                .any(|o| o.size() == t.size() && o.name() == t.name())
            {
                return Err(FormationError::Config {
                    path: format!("template[{i}].name"),
                    message: format!("{} is listed twice for {} robots", t.name(), t.size()),
                });
            }
            out.push(t);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_size_up_to_64_has_templates_with_slots_inside_their_hull() {
        let lib = TemplateLibrary::thesis_defaults();
        for n in 1..=MAX_TEAM_SIZE {
            let ts = lib.for_size(n).unwrap();
            assert!(!ts.is_empty());
            for t in ts {
                assert_eq!(t.size(), n, "{}", t.name());
                if n > 1 {
                    assert!((t.min_distance() - 1.0).abs() < 1e-9, "{} {}", n, t.name());
                }
                for s in t.slots() {
                    assert!(hull_contains(t.vertices(), s, 1e-9), "{n} {}", t.name());
                }
                let centroid = t.slots().iter().sum::<Vector3<f64>>() / n as f64;
                assert!(centroid.norm() < 1e-9);
            }
        }
        assert!(lib.for_size(0).is_err());
        assert!(lib.for_size(65).is_err());
    }

    #[test]
    fn thesis_defaults_are_named_in_preference_order() {
        let lib = TemplateLibrary::thesis_defaults();
        let names = |n| {
            lib.for_size(n)
                .unwrap()
                .iter()
                .map(|t| t.name().to_string())
                .collect::<Vec<_>>()
        };
        assert_eq!(names(2), ["line"]);
        assert_eq!(names(3), ["triangle", "line"]);
        assert_eq!(names(4), ["square", "diamond"]);
        assert_eq!(names(8), ["2x4x1", "2x2x2"]);
        assert_eq!(names(16), ["4x4x1", "2x8x1", "2x4x2"]);
        assert_eq!(names(1), ["point"]);
        assert_eq!(names(5), ["grid", "disc", "line"]);
        let square = lib.find(4, "square").unwrap();
        assert_eq!(square.vertices().len(), 4);
        assert_eq!(lib.find(16, "2x4x2").unwrap().vertices().len(), 8);
        assert_eq!(lib.find(16, "4x4x1").unwrap().vertices().len(), 4);
    }

    #[test]
    fn hull_containment_in_every_dimension() {
        let v = |x, y, z| Vector3::new(x, y, z);
        let cube: Vec<_> = grid_slots(2, 2, 2);
        assert!(hull_contains(&cube, &v(0.5, 0.5, 0.5), 1e-9));
        assert!(!hull_contains(&cube, &v(0.5, 0.5, 1.1), 1e-9));
        let square = vec![
            v(0.0, 0.0, 0.0),
            v(1.0, 0.0, 0.0),
            v(0.0, 1.0, 0.0),
            v(1.0, 1.0, 0.0),
        ];
        assert!(hull_contains(&square, &v(0.2, 0.9, 0.0), 1e-9));
        assert!(!hull_contains(&square, &v(0.2, 0.9, 0.1), 1e-9));
        assert!(!hull_contains(&square, &v(1.2, 0.9, 0.0), 1e-9));
        let seg = vec![v(0.0, 0.0, 0.0), v(0.0, 2.0, 0.0)];
        assert!(hull_contains(&seg, &v(0.0, 1.0, 0.0), 1e-9));
        assert!(!hull_contains(&seg, &v(0.0, 2.5, 0.0), 1e-9));
        assert!(hull_contains(&[v(1.0, 1.0, 1.0)], &v(1.0, 1.0, 1.0), 1e-9));
    }

    #[test]
    fn configured_templates_are_validated_with_key_paths() {
        let bad = r#"
            [[template]]
            name = "wedge"
            slots = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
            vertices = [[0, 0, 0], [1, 0, 0]]
        "#;
        let e = TemplateLibrary::from_toml_str(bad).unwrap_err();
        assert!(
            matches!(&e, FormationError::Config { path, .. } if path == "template[0].vertices"),
            "{e}"
        );
        let unknown = "[[template]]\nname = \"a\"\nslots = [[0,0,0]]\ncolour = 1\n";
        let e = TemplateLibrary::from_toml_str(unknown).unwrap_err();
        let FormationError::Toml(toml_error) = &e else {
            panic!("{e:?}");
        };
        // The source is toml's error; the chain reads as one line, with toml's message.
        let source = std::error::Error::source(&e).expect("a source");
        let message = toml_error.inner().message();
        assert!(message.contains("colour"), "{message}");
        assert_eq!(
            format!("{e}: {source}"),
            format!("templates TOML: {message}")
        );
        assert!(source.source().is_none());
        let nan = "[[template]]\nname = \"a\"\nslots = [[0,0,0],[nan,0,0]]\n";
        let e = TemplateLibrary::from_toml_str(nan).unwrap_err();
        assert!(
            matches!(&e, FormationError::Config { path, .. } if path == "template[0].slots[1]"),
            "{e}"
        );
        let d0 = "[[template]]\nname = \"a\"\nslots = [[0,0,0],[1,0,0]]\nmin_distance = 2.0\n";
        let e = TemplateLibrary::from_toml_str(d0).unwrap_err();
        assert!(
            matches!(&e, FormationError::Config { path, .. } if path == "template[0].min_distance"),
            "{e}"
        );
    }

    #[test]
    fn configured_sizes_replace_the_defaults() {
        let t = "[[template]]\nname = \"column\"\nslots = [[0,0,0],[1,0,0],[2,0,0],[3,0,0]]\ncost = 0.5\n";
        let lib = TemplateLibrary::from_toml_str(t).unwrap();
        let four = lib.for_size(4).unwrap();
        assert_eq!(four.len(), 1);
        assert_eq!(four[0].name(), "column");
        assert_eq!(four[0].cost(), 0.5);
        assert_eq!(lib.for_size(16).unwrap().len(), 3);
    }

    #[test]
    fn shipped_templates_file_matches_the_built_in_defaults() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/templates.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let file: TemplatesFile = toml::from_str(&text).unwrap();
        let built = file.build().unwrap();
        let lib = TemplateLibrary::thesis_defaults();
        for t in &built {
            let d = lib.find(t.size(), t.name()).unwrap();
            assert!(same_shape(t.slots(), d.slots()), "{}", t.name());
            assert_eq!(t.cost(), d.cost());
            assert!((t.min_distance() - d.min_distance()).abs() < 1e-12);
        }
        for n in [2, 3, 4, 8, 16] {
            assert_eq!(
                built.iter().filter(|t| t.size() == n).count(),
                lib.for_size(n).unwrap().len()
            );
        }
    }
}

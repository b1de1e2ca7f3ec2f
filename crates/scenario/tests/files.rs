//! Scenario parsing: shipped files are valid; unknown keys and out-of-range values are
//! rejected with the key named.

mod common;

use common::{MINIMAL, load};
use protocol::Method;
use scenario::{Scenario, ScenarioError};

fn err(text: &str) -> String {
    match Scenario::from_toml_str(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn invalid_key(text: &str) -> String {
    match Scenario::from_toml_str(text) {
        Err(ScenarioError::Invalid { key, .. }) => key,
        other => panic!("expected an invalid value, got {other:?}"),
    }
}

#[test]
fn minimal_scenario_takes_the_thesis_defaults() {
    let s = Scenario::from_toml_str(MINIMAL).unwrap();
    assert_eq!(s.method.f_f, 1.0);
    assert_eq!(s.method.tau, 3.0);
    assert_eq!(s.method.r_b, 6.0);
    assert_eq!(s.radio.range, 3.0);
    assert_eq!(s.robot.max_speed, 2.0);
    assert_eq!(s.method.f_int, 1.0);
    assert_eq!(s.planner.rate, 5.0);
    assert_eq!(s.variants().len(), 1);
}

#[test]
fn unknown_keys_are_rejected_by_name() {
    let cases = [
        ("colour = \"red\"\n", "colour"),
        ("[robot]\nradius = 0.3\nwingspan = 1.0\n", "wingspan"),
        ("[method]\ntau_s = 3.0\n", "tau_s"),
        ("[radio]\nrange = 3.0\nrange_m = 2.0\n", "range_m"),
        ("[planner]\nhorizon = 1.0\n", "horizon"),
        ("[goal]\ntolerance = 1.0\n", "tolerance"),
        ("[sweep]\noffsets = []\n", "offsets"),
        (
            "[[obstacles]]\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 1.0]\nheight = 2.0\n",
            "height",
        ),
    ];
    for (extra, key) in cases {
        let e = err(&format!("{MINIMAL}{extra}"));
        assert!(e.contains(key), "{key}: {e}");
    }
    let e = err(&MINIMAL.replace("id = 2\n", "id = 2\nspeed = 1.0\n"));
    assert!(e.contains("speed"), "{e}");
    let e = err(&MINIMAL.replace("kind = \"fixed\"", "kind = \"fixed\", speed = 1.0"));
    assert!(e.contains("speed"), "{e}");
}

#[test]
fn out_of_range_values_name_their_key_path() {
    let cases = [
        (
            MINIMAL.replace("position = [0.0, 2.0, 1.0]", "position = [0.0, nan, 1.0]"),
            "scenario.agents[2].position",
        ),
        (MINIMAL.replace("duration = 2.0", "duration = -1.0"), "scenario.duration"),
        (format!("{MINIMAL}[method]\nf_f = 0.0\n"), "scenario.method.f_f"),
        (format!("{MINIMAL}[method]\nr_b = inf\n"), "scenario.method.r_b"),
        (format!("{MINIMAL}[method]\nalpha_d = 0.5\n"), "scenario.method.alpha_d"),
        (
            format!("{MINIMAL}[method]\nalpha_d_relaxations = [1.1, 0.9]\n"),
            "scenario.method.alpha_d_relaxations[1]",
        ),
        (format!("{MINIMAL}[robot]\nmax_speed = -2.0\n"), "scenario.robot.max_speed"),
        (format!("{MINIMAL}[planner]\nrate = 3.0\n"), "scenario.planner.rate"),
        (
            format!("{MINIMAL}[simulation]\nmotion_step = 0.0\n"),
            "scenario.simulation.motion_step",
        ),
        (format!("{MINIMAL}[radio]\nrange = 0.0\n"), "scenario.radio.range"),
        (
            format!("{MINIMAL}[[faults]]\nat = 1.0\nkind = \"crash\"\nnode = 9\n"),
            "scenario.faults[0]",
        ),
        (
            MINIMAL.replace("members = [0, 1, 2]", "members = [0, 1, 7]"),
            "scenario.teams[0].members[2]",
        ),
        (
            MINIMAL.replace("members = [0, 1, 2]", "members = [0, 1]"),
            "scenario.teams",
        ),
        (MINIMAL.replace("id = 2", "id = 1"), "scenario.agents[2].id"),
        (
            MINIMAL.replace(
                "kind = \"fixed\", position = [3.0, 1.0, 1.0]",
                "kind = \"circle\", centre = [0.0, 0.0, 1.0], radius = 0.0, speed = 1.0, phase = 0.0",
            ),
            "scenario.teams[0].reference.radius",
        ),
        (
            format!("{MINIMAL}[[obstacles]]\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, -1.0, 1.0]\n"),
            "scenario.obstacles[0].max",
        ),
        (
            format!(
                "{MINIMAL}[[obstacles]]\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 1.0]\n\
                 motion = {{ kind = \"waypoints\", points = [[2.0, [0.0, 0.0, 0.0]], [1.0, [1.0, 0.0, 0.0]]] }}\n"
            ),
            "scenario.obstacles[0].motion.points[1].time",
        ),
        (
            format!("{MINIMAL}[sweep]\nstart_offsets = [[0.0, 0.0, 0.0], [1.0, nan, 0.0]]\n"),
            "scenario.sweep.start_offsets[1]",
        ),
        (format!("{MINIMAL}[goal]\nagent_tolerance = 0.0\n"), "scenario.goal.agent_tolerance"),
    ];
    for (text, key) in cases {
        assert_eq!(invalid_key(&text), key);
        assert!(err(&text).starts_with(&format!("{key}: ")));
    }
}

#[test]
fn a_sweep_of_more_variants_than_the_limit_is_refused_before_they_are_listed() {
    let random = include_str!("../../../configs/scenarios/thesis-random.toml");
    assert!(random.contains("count = 30,"));
    for count in ["1000000000000", "9223372036854775807"] {
        let text = random.replace("count = 30,", &format!("count = {count},"));
        assert_eq!(invalid_key(&text), "scenario.sweep", "count = {count}");
    }
    let limit = random.replace(
        "count = 30,",
        &format!("count = {},", scenario::MAX_VARIANTS),
    );
    let s = Scenario::from_toml_str(&limit).unwrap();
    assert_eq!(s.variants().len(), scenario::MAX_VARIANTS);
}

#[test]
fn shipped_scenarios_are_valid() {
    let dir = common::scenario_path("");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let text = std::fs::read_to_string(&path).unwrap();
            Scenario::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 3);
}

#[test]
fn thesis_static_sweeps_thirteen_starts_for_both_methods() {
    let s = load("thesis-static.toml");
    assert_eq!(s.duration, 20.0);
    let v = s.variants();
    assert_eq!(v.len(), 26);
    let centre = |i: usize| {
        s.agents
            .iter()
            .map(|a| a.position + v[i].start_offset)
            .sum::<geom::Vec3>()
            / 4.0
    };
    for (i, y) in (2..=14).rev().enumerate() {
        let c = centre(i);
        assert!(
            (c - geom::Vec3::new(2.0, y as f64, 6.0)).norm() < 1e-12,
            "{i}: {c}"
        );
        assert_eq!(v[i].method, Method::Gdofcr);
        assert_eq!(v[i + 13].method, Method::Original);
    }
    let c = load("thesis-consensus.toml");
    let cv = c.variants();
    assert_eq!(cv.len(), 2);
    assert!(cv[0].obstacle_consensus && !cv[1].obstacle_consensus);
}

#[test]
fn thesis_static_layout_matches_the_description() {
    use geom::{MinNormWorkspace, Vec3};
    use world::World;
    use world::collision::CollisionWorkspace;
    let s = load("thesis-static.toml");
    let world = World::from_specs(&s.obstacles).unwrap();
    let mut ws = MinNormWorkspace::default();
    let mut cw = CollisionWorkspace::default();
    let central = world
        .obstacles
        .iter()
        .position(|o| o.name == "central")
        .unwrap();
    let reference = geom::Vec3::new(14.0, 8.0, 6.0);
    for v in &s.variants()[..13] {
        let starts: Vec<Vec3> = s
            .agents
            .iter()
            .map(|a| a.position + v.start_offset)
            .collect();
        let centre = starts.iter().sum::<Vec3>() / 4.0;
        for p in &starts {
            for o in &world.obstacles {
                assert!(!cw.robot_hits_obstacle(
                    p,
                    s.robot.shape(),
                    o.shape.vertices(),
                    &Vec3::zeros()
                ));
            }
        }
        // Frontal starts (y = 7..9): everything is out of sight at 0 s, and the straight
        // line to the reference runs into the central obstacle.
        if (7.0..=9.0).contains(&centre.y) {
            for p in &starts {
                assert!(world.sense(0.0, p, s.method.r_b, &mut ws).is_empty(), "{p}");
            }
            let hull = &world.obstacles[central].shape;
            let blocked = (0..=100).any(|k| {
                let q = centre + (reference - centre) * (k as f64 / 100.0);
                hull.contains(&q, 0.0)
            });
            assert!(blocked, "start {centre}");
        }
    }
}

#[test]
fn references_and_obstacle_motions_parse_in_every_form() {
    let text = MINIMAL.replace(
        "reference = { kind = \"fixed\", position = [3.0, 1.0, 1.0] }",
        "reference = { kind = \"setpoints\", points = [[0.0, [30.0, 10.0, 5.0]], [40.0, [90.0, 10.0, 5.0]]] }",
    ) + r#"
[[obstacles]]
vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
motion = { kind = "constant_velocity", velocity = [0.5, 0.0, 0.0] }

[[obstacles]]
min = [5.0, 5.0, 0.0]
max = [6.0, 6.0, 2.0]
motion = { kind = "waypoints", points = [[0.0, [0.0, 0.0, 0.0]], [10.0, [0.0, -4.0, 0.0]]] }
"#;
    let s = Scenario::from_toml_str(&text).unwrap();
    let r = &s.teams[0].reference;
    assert_eq!(r.position_at(10.0), geom::Vec3::new(30.0, 10.0, 5.0));
    assert_eq!(r.position_at(41.0), geom::Vec3::new(90.0, 10.0, 5.0));
    let world = world::World::from_specs(&s.obstacles).unwrap();
    assert_eq!(
        world.obstacles[1].velocity_at(5.0),
        geom::Vec3::new(0.0, -0.4, 0.0)
    );

    let circle = MINIMAL.replace(
        "kind = \"fixed\", position = [3.0, 1.0, 1.0]",
        "kind = \"circle\", centre = [10.0, 8.0, 6.0], radius = 4.0, speed = 0.8, phase = 0.0",
    );
    let s = Scenario::from_toml_str(&circle).unwrap();
    let p = s.teams[0].reference.position_at(0.0);
    assert!((p - geom::Vec3::new(14.0, 8.0, 6.0)).norm() < 1e-12);
}

#[test]
fn a_start_with_a_body_outside_the_workspace_is_refused_by_agent() {
    let ws = "[workspace]\nmin = [-1.0, -1.0, 0.0]\nmax = [5.0, 5.0, 3.0]\n";
    // Inside with room for the body (radius 0.25, half height 0.1).
    Scenario::from_toml_str(&format!("{MINIMAL}{ws}")).expect("inside");
    // Agent 1's centre is inside, its body is not: 0.05 m above the floor, less than
    // the half height.
    let low = MINIMAL.replace("position = [0.0, 1.0, 1.0]", "position = [0.0, 1.0, 0.05]");
    assert_eq!(
        invalid_key(&format!("{low}{ws}")),
        "scenario.agents[1].position"
    );
    // A sweep offset that moves agent 2 past the wall is refused too.
    let sweep = "[sweep]\nstart_offsets = [[0.0, 0.0, 0.0], [0.0, 2.9, 0.0]]\n";
    let e = err(&format!("{MINIMAL}{ws}{sweep}"));
    assert!(
        e.contains("scenario.agents[2].position") && e.contains("offset 1"),
        "{e}"
    );
}

#[test]
fn the_example_agent_file_sets_up_drone_0_exactly_as_thesis_static_does() {
    let path = common::scenario_path("../agents/agent-0.toml");
    let file = scenario::AgentFile::from_toml_str(&std::fs::read_to_string(path).unwrap())
        .expect("valid agent file");
    assert_eq!(file.clock.map(|c| c.epoch), Some(1_797_465_600));
    let from_file = file.setup().unwrap();
    let from_scenario = scenario::agent_setup(&load("thesis-static.toml"), 0, 0).unwrap();
    // The same agent, planner and radio range (Debug: the configs hold no NaN).
    assert_eq!(
        format!("{:?}", from_file.config),
        format!("{:?}", from_scenario.config)
    );
    assert_eq!(from_file.reference, from_scenario.reference);
    assert_eq!(from_file.planner, from_scenario.planner);
    assert_eq!(from_file.planner_rate, from_scenario.planner_rate);
    assert_eq!(from_file.radio_range, from_scenario.radio_range);
}

#[test]
fn agent_files_are_checked_with_the_key_named() {
    let base = "id = 1\nteam = [0, 1]\n[reference]\nkind = \"fixed\"\nposition = [1.0, 2.0, 3.0]\n";
    assert!(scenario::AgentFile::from_toml_str(base).is_ok());
    let key = |text: &str| match scenario::AgentFile::from_toml_str(text) {
        Err(ScenarioError::Invalid { key, .. }) => key,
        other => panic!("expected an invalid value, got {other:?}"),
    };
    assert_eq!(
        key(&base.replace("team = [0, 1]", "team = [0, 2]")),
        "agent.team"
    );
    assert_eq!(
        key(&format!("{base}[robot]\nradius = -1.0\n")),
        "agent.robot.radius"
    );
    assert_eq!(
        key(&format!("radio_range = 0.0\n{base}")),
        "agent.radio_range"
    );
    assert!(matches!(
        scenario::AgentFile::from_toml_str(&format!("bogus = 1\n{base}")),
        Err(ScenarioError::Parse(_))
    ));
}

//! Goal subsets (`goal_fraction`, `goal_split_seed`, `goal_holdout`): training and held-out
//! goals partition the goal space, episodes draw only from their set, and the split is a
//! pure function of the keys.

use marlui_env::config::{Value, build};
use marlui_env::task::GoalSplit;
use marlui_env::{AnyTask, Env, Task};

fn params(p: &[(&str, Value)]) -> Vec<(String, Value)> {
    p.iter()
        .map(|(k, v)| ((*k).to_string(), v.clone()))
        .collect()
}

fn env(task: &str, p: &[(&str, Value)]) -> Env {
    let (t, c) = build(task, &params(p)).unwrap();
    Env::new(t, c).unwrap()
}

fn goal_index(e: &Env) -> u64 {
    match e.task() {
        AnyTask::Character(c) => c.goal_index(),
        AnyTask::Photo(p) => p.goal_index(),
        _ => unreachable!(),
    }
}

fn goal_and_input(e: &Env) -> (Vec<usize>, Vec<usize>) {
    match e.task() {
        AnyTask::Character(c) => (c.goal().to_vec(), c.input().to_vec()),
        _ => unreachable!(),
    }
}

fn split(fraction: f64, seed: u64, holdout: bool) -> GoalSplit {
    GoalSplit {
        fraction,
        seed,
        holdout,
    }
}

fn members(s: GoalSplit) -> Vec<u32> {
    s.members(5, 3).unwrap().unwrap().to_vec()
}

#[test]
fn train_and_holdout_partition_the_goals_near_the_fraction() {
    for seed in [0u64, 1, 7, 12345] {
        let train = members(split(0.5, seed, false));
        let hold = members(split(0.5, seed, true));
        assert!(train.iter().all(|i| !hold.contains(i)), "disjoint");
        let mut all: Vec<u32> = train.iter().chain(&hold).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..243).collect::<Vec<u32>>(), "cover all 3^5 goals");
        let share = train.len() as f64 / 243.0;
        assert!((share - 0.5).abs() < 0.1, "seed {seed}: {share}");
        // A larger fraction keeps every goal of a smaller one.
        let big = members(split(0.8, seed, false));
        assert!(train.iter().all(|i| big.contains(i)));
        assert!((big.len() as f64 / 243.0 - 0.8).abs() < 0.1);
    }
    // The share over a larger space (4^7 = 16384 goals) is close to the fraction.
    let s = split(0.3, 2, false);
    let n = s.members(7, 4).unwrap().unwrap().len() as f64;
    assert!((n / 16384.0 - 0.3).abs() < 0.02, "{n}");
}

#[test]
fn the_split_is_deterministic_and_depends_on_the_seed() {
    assert_eq!(members(split(0.5, 3, false)), members(split(0.5, 3, false)));
    assert_ne!(members(split(0.5, 3, false)), members(split(0.5, 4, false)));
    // The rule of the docs, written out: u(i) = splitmix64(i ^ splitmix64(seed)) / 2^64.
    let s = split(0.5, 3, false);
    let mut k = 3u64;
    let key = marlui_env::rng::splitmix64(&mut k);
    for i in 0..243u64 {
        let mut t = i ^ key;
        let u = (marlui_env::rng::splitmix64(&mut t) >> 11) as f64 / (1u64 << 53) as f64;
        assert_eq!(s.in_training_set(i), u < 0.5);
    }
}

#[test]
fn sampled_goals_stay_in_their_set_and_cover_it() {
    for task in ["character_creation", "photo_menu"] {
        for holdout in [false, true] {
            let p = [
                ("goal_fraction", Value::Float(0.5)),
                ("goal_split_seed", Value::Int(9)),
                ("goal_holdout", Value::Bool(holdout)),
            ];
            let set = members(split(0.5, 9, holdout));
            let mut e = env(task, &p);
            let mut seen = vec![false; 243];
            e.reset(Some(1), None);
            for r in 0..4000 {
                // Uniform, curriculum-like and fixed initial states all keep the goal.
                e.reset(None, if r % 3 == 0 { Some(1 + r % 5) } else { None });
                let g = goal_index(&e);
                assert!(set.binary_search(&(g as u32)).is_ok(), "{task}: goal {g}");
                assert_eq!(e.goal_in_training_set(), Some(!holdout));
                assert!(!e.task().success(), "an episode never starts solved");
                seen[g as usize] = true;
            }
            let n_seen = seen.iter().filter(|&&s| s).count();
            assert_eq!(
                n_seen,
                set.len(),
                "{task} holdout={holdout}: every goal is drawn"
            );
        }
    }
}

#[test]
fn same_split_same_episodes_and_fraction_one_changes_nothing() {
    let p = [
        ("goal_fraction", Value::Float(0.4)),
        ("goal_split_seed", Value::Int(2)),
    ];
    let (mut a, mut b) = (env("character_creation", &p), env("character_creation", &p));
    a.reset(Some(8), None);
    b.reset(Some(8), None);
    for _ in 0..200 {
        a.reset(None, None);
        b.reset(None, None);
        assert_eq!(goal_and_input(&a), goal_and_input(&b));
    }
    // fraction = 1 without holdout: the same RNG stream as without the keys.
    let one = [
        ("goal_fraction", Value::Float(1.0)),
        ("goal_split_seed", Value::Int(77)),
        ("goal_holdout", Value::Bool(false)),
    ];
    let (mut a, mut b) = (
        env("character_creation", &[]),
        env("character_creation", &one),
    );
    for s in 0..300 {
        a.reset(Some(s), None);
        b.reset(Some(s), None);
        assert_eq!(goal_and_input(&a), goal_and_input(&b));
        assert_eq!(a.position(), b.position());
        assert_eq!(b.goal_in_training_set(), Some(true));
    }
    assert_eq!(env("number_entry", &[]).goal_in_training_set(), None);
}

#[test]
fn bad_splits_are_config_errors() {
    let err = |task: &str, p: &[(&str, Value)]| build(task, &params(p)).unwrap_err().0;
    for f in [0.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
        let e = err("character_creation", &[("goal_fraction", Value::Float(f))]);
        assert!(e.contains("goal_fraction must be in (0, 1]"), "{e}");
    }
    let e = err("photo_menu", &[("goal_holdout", Value::Bool(true))]);
    assert!(e.contains("held-out set") && e.contains("empty"), "{e}");
    let e = err(
        "character_creation",
        &[("goal_fraction", Value::Float(1e-9))],
    );
    assert!(e.contains("training set") && e.contains("empty"), "{e}");
    let e = err(
        "character_creation",
        &[
            ("n_attr", Value::Int(12)),
            ("goal_fraction", Value::Float(0.5)),
        ],
    );
    assert!(e.contains("65536"), "{e}");
    // Without a split, a large goal space is fine.
    build("character_creation", &params(&[("n_attr", Value::Int(40))])).unwrap();
    let e = err("character_creation", &[("goal_split_seed", Value::Int(-1))]);
    assert!(
        e.contains("goal_split_seed must be a non-negative integer"),
        "{e}"
    );
    let e = err("photo_menu", &[("goal_holdout", Value::Str("yes".into()))]);
    assert!(e.contains("goal_holdout must be a bool"), "{e}");
    let e = err(
        "photo_menu",
        &[("goal_fraction", Value::Str("half".into()))],
    );
    assert!(e.contains("goal_fraction must be a number"), "{e}");
    let e = err("number_entry", &[("goal_fraction", Value::Float(0.5))]);
    assert!(e.contains("unknown config key"), "{e}");
}

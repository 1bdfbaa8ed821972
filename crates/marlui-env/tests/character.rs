//! Character creation through the public API: layout-implied action counts, oracle, rewards,
//! curriculum, truncation, determinism, batched stepping.

use marlui_env::config::{Value, build};
use marlui_env::policies::run_episode;
use marlui_env::rng::{Rng, splitmix64};
use marlui_env::{Agent, BatchOut, Env, InterfacePolicy, Phase, Task, VecEnv};

fn env(params: &[(&str, Value)]) -> Env {
    let p: Vec<(String, Value)> = params
        .iter()
        .map(|(k, v)| ((*k).to_string(), v.clone()))
        .collect();
    let (t, c) = build("character_creation", &p).unwrap();
    Env::new(t, c).unwrap()
}

fn obs(e: &Env, a: Agent) -> Vec<f32> {
    let mut o = vec![0.0; e.obs_dim(a)];
    e.write_obs(a, &mut o);
    o
}

/// Decodes (input, goal) values per attribute from the user observation, independently of the
/// task code: the layout is p(2) | m | x | g.
fn decode(o: &[f32], n_attr: usize, n_per: usize, n_tool: usize) -> (Vec<usize>, Vec<usize>) {
    let n_items = n_attr * n_per;
    let x0 = 2 + n_items * n_tool;
    let g0 = x0 + n_items;
    let val = |base: usize, a: usize| {
        (0..n_per)
            .find(|&v| o[base + a * n_per + v] == 1.0)
            .unwrap()
    };
    (
        (0..n_attr).map(|a| val(x0, a)).collect(),
        (0..n_attr).map(|a| val(g0, a)).collect(),
    )
}

fn erf(x: f64) -> f64 {
    // Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7).
    let s = x.signum();
    let x = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t
            + 0.254_829_592)
            * t
            * (-x * x).exp();
    s * y
}

fn phi(x: f64) -> f64 {
    0.5 * (1.0 + erf(x / 2f64.sqrt()))
}

#[test]
fn scripted_user_on_static_ui_needs_the_layout_implied_number_of_actions() {
    for &(n_attr, n_per, n_tool) in &[(5usize, 3usize, 3usize), (7, 5, 3), (4, 2, 3), (3, 7, 2)] {
        let mut e = env(&[
            ("n_attr", Value::Int(n_attr as i64)),
            ("n_per_attr", Value::Int(n_per as i64)),
            ("n_toolbar", Value::Int(n_tool as i64)),
            ("endpoint_noise", Value::Bool(false)),
            ("max_steps", Value::Int(1000)),
        ]);
        let pages_per_attr = n_per.div_ceil(n_tool);
        let mut rng = Rng::new(3);
        for k in 1..=n_attr {
            for seed in 0..40u64 {
                e.reset(Some(seed * 100 + k as u64), Some(k));
                let (x, g) = decode(&obs(&e, Agent::User), n_attr, n_per, n_tool);
                let diff: Vec<usize> = (0..n_attr).filter(|&a| x[a] != g[a]).collect();
                assert_eq!(diff.len(), k);
                // Pages are visited in order from page 0 by "Next"; the user picks every needed
                // item on the way, so it presses Next up to the page of the last needed item.
                let last_page = diff
                    .iter()
                    .map(|&a| a * pages_per_attr + g[a] / n_tool)
                    .max()
                    .unwrap();
                let info = run_episode(&mut e, InterfacePolicy::Static, &mut rng).unwrap();
                assert!(info.success);
                assert_eq!(
                    info.n_actions as usize,
                    k + last_page,
                    "sizes ({n_attr},{n_per},{n_tool}) k={k} x={x:?} g={g:?}"
                );
            }
        }
    }
}

#[test]
fn thesis_worst_case_static_is_nine_actions() {
    // Thesis Table "desc", static ("Heuristic") row at IAD 5: 9.000 ± 0.000.
    let mut e = env(&[("endpoint_noise", Value::Bool(false))]);
    let mut rng = Rng::new(0);
    for seed in 0..20 {
        e.reset(Some(seed), Some(5));
        let info = run_episode(&mut e, InterfacePolicy::Static, &mut rng).unwrap();
        assert_eq!(info.n_actions, 9);
    }
}

#[test]
fn goal_oracle_needs_one_action_per_differing_attribute() {
    for &(n_attr, n_per, n_tool) in &[(5usize, 3usize, 3usize), (8, 4, 2), (3, 3, 5)] {
        let mut e = env(&[
            ("n_attr", Value::Int(n_attr as i64)),
            ("n_per_attr", Value::Int(n_per as i64)),
            ("n_toolbar", Value::Int(n_tool as i64)),
            ("endpoint_noise", Value::Bool(false)),
        ]);
        let mut rng = Rng::new(1);
        for k in 1..=n_attr {
            for seed in 0..30 {
                e.reset(Some(seed), Some(k));
                let info = run_episode(&mut e, InterfacePolicy::Oracle, &mut rng).unwrap();
                assert!(info.success);
                assert_eq!(info.n_actions as usize, k);
                assert_eq!(info.initial_differences as usize, k);
            }
        }
    }
}

#[test]
fn random_interface_is_worse_than_static_on_average() {
    let mut e = env(&[
        ("endpoint_noise", Value::Bool(false)),
        ("max_steps", Value::Int(200)),
    ]);
    let mut rng = Rng::new(5);
    let (mut s, mut r) = (0u32, 0u32);
    for seed in 0..300 {
        e.reset(Some(seed), None);
        s += run_episode(&mut e, InterfacePolicy::Static, &mut rng)
            .unwrap()
            .n_actions;
        e.reset(Some(seed), None);
        r += run_episode(&mut e, InterfacePolicy::Random, &mut rng)
            .unwrap()
            .n_actions;
    }
    assert!(r > s, "random {r} vs static {s}");
}

#[test]
fn reward_is_the_thesis_formula_with_who_and_sdp_times() {
    let alpha = 0.3;
    let mut e = env(&[
        ("alpha", Value::Float(alpha)),
        ("endpoint_noise", Value::Bool(false)),
    ]);
    for seed in 0..50 {
        e.reset(Some(seed), None);
        let o = obs(&e, Agent::User);
        let p = e.position();
        assert!((f64::from(o[0]) - p[0]).abs() < 1e-6 && (f64::from(o[1]) - p[1]).abs() < 1e-6);
        let slot = (seed % 4) as i64;
        e.step(&[0, 0, 0], slot, None).unwrap();
        let (x, g) = decode(&obs(&e, Agent::User), 5, 3, 3);
        let mismatched = x.iter().zip(&g).filter(|(a, b)| a != b).count() as f64;
        // Four equal slots in a row, square, centred at y = 0.5; sigma = width / 6.
        let w = 0.25;
        let c = [(slot as f64 + 0.5) * w, 0.5];
        let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2))
            .sqrt()
            .max(1e-4);
        let sigma = w / 6.0;
        let t_m = (0.12 / (sigma / d).powf(0.4)).powf(1.0 / 0.6) + 0.092;
        // First decision of a fresh user: novice visual search over 4 visible elements.
        let t_d = 0.2 + 0.1 * 4.0;
        let success = if mismatched == 0.0 { 1.0 } else { 0.0 };
        let expect = alpha * (-mismatched / 5.0) - (1.0 - alpha) * (t_d + t_m) + success;
        for a in [Agent::User, Agent::Interface] {
            assert!(
                (e.reward(a) - expect).abs() < 1e-9,
                "{} vs {expect}",
                e.reward(a)
            );
        }
        assert!(
            (e.info().task_time - (t_d + t_m)).abs() < 1e-6,
            "{} vs {}",
            e.info().task_time,
            t_d + t_m
        );
        // The endpoint is the slot centre without noise.
        let o2 = obs(&e, Agent::Interface);
        assert!((f64::from(o2[0]) - c[0]).abs() < 1e-6);
    }
}

#[test]
fn expertise_lowers_decision_time_over_repeated_exposures() {
    let mut e = env(&[
        ("endpoint_noise", Value::Bool(false)),
        ("max_steps", Value::Int(100)),
    ]);
    e.reset(Some(1), Some(5));
    let mut times = Vec::new();
    for _ in 0..10 {
        // Next is always at slot 3 and always visible: exposures accumulate.
        let before = e.info().task_time;
        let p = e.position();
        e.step(&[0, 0, 0], 3, None).unwrap();
        let t_m = (0.12 / ((0.25 / 6.0) / ((p[0] - 0.875).hypot(p[1] - 0.5)).max(1e-4)).powf(0.4))
            .powf(1.0 / 0.6)
            + 0.092;
        times.push(e.info().task_time - before - t_m);
    }
    for w in times.windows(2) {
        assert!(w[1] < w[0], "{times:?}");
    }
    // SDP interpolation with e = 1 − 1/(1 + c) after c earlier selections of Next at slot 3.
    let (t_vs, t_hh) = (0.2 + 0.1 * 4.0, 0.2 + 0.15 * 5f64.log2());
    for (c, &t) in times.iter().enumerate() {
        let e = 1.0 - 1.0 / (1.0 + c as f64);
        assert!(
            (t - ((1.0 - e) * t_vs + e * t_hh)).abs() < 1e-9,
            "c={c}: {t}"
        );
    }
}

#[test]
fn endpoint_noise_gives_the_gaussian_hit_rate() {
    for frac in [1.0 / 6.0, 1.0 / 4.13] {
        let mut e = env(&[
            ("sigma_fraction", Value::Float(frac)),
            ("max_steps", Value::Int(1_000_000)),
        ]);
        e.reset(Some(9), Some(5));
        let (mut hits, n) = (0u32, 40_000u32);
        for _ in 0..n {
            // Aim at slot 1 (a middle slot: the UI-border clamp cannot turn a miss into a hit).
            // Clicking items changes the input but the episode is long enough; restart if done.
            if e.phase() == Phase::Done {
                e.reset(None, Some(5));
            }
            e.step(&[0, 0, 0], 1, None).unwrap();
            hits += u32::from(e.info().hit);
        }
        let p1 = 2.0 * phi(0.5 / frac) - 1.0;
        let expect = p1 * p1;
        let got = f64::from(hits) / f64::from(n);
        assert!(
            (got - expect).abs() < 0.004,
            "frac {frac}: {got} vs {expect}"
        );
    }
}

#[test]
fn curriculum_draws_rounded_clipped_normal_differences() {
    for mean in [1.0, 2.7, 4.6] {
        let mut e = env(&[("iad_mean", Value::Float(mean))]);
        e.reset(Some(4), None);
        let n = 20_000;
        let mut counts = [0u32; 6];
        for _ in 0..n {
            e.reset(None, None);
            counts[e.info().initial_differences as usize] += 1;
        }
        assert_eq!(counts[0], 0);
        for (k, &count) in counts.iter().enumerate().skip(1) {
            let lo = if k == 1 {
                f64::NEG_INFINITY
            } else {
                k as f64 - 0.5
            };
            let hi = if k == 5 {
                f64::INFINITY
            } else {
                k as f64 + 0.5
            };
            let p = phi(hi - mean) - phi(lo - mean);
            let f = f64::from(count) / f64::from(n);
            assert!((f - p).abs() < 0.015, "mean {mean} k {k}: {f} vs {p}");
        }
    }
}

#[test]
fn truncation_at_the_step_limit() {
    let mut e = env(&[
        ("endpoint_noise", Value::Bool(false)),
        ("max_steps", Value::Int(7)),
    ]);
    e.reset(Some(2), Some(3));
    for i in 0..7 {
        assert!(!e.truncated());
        // Next only: the input never changes.
        e.step(&[0, 0, 0], 3, None).unwrap();
        assert_eq!(e.truncated(), i == 6);
        assert!(!e.terminated());
    }
    assert_eq!(e.phase(), Phase::Done);
    assert!(e.step(&[0, 0, 0], 3, None).is_err());
}

#[test]
fn default_time_limit_is_twice_the_items() {
    let e = env(&[("n_attr", Value::Int(4)), ("n_per_attr", Value::Int(5))]);
    assert_eq!(e.max_steps(), 40);
}

#[test]
fn bad_actions_name_the_agent_and_space_and_change_nothing() {
    let mut e = env(&[]);
    e.reset(Some(0), None);
    let before = (obs(&e, Agent::User), obs(&e, Agent::Interface));
    let err = e.step(&[0, 0], 0, None).unwrap_err();
    assert_eq!(err.agent, "interface");
    assert!(
        err.to_string().contains("MultiDiscrete([16, 16, 16])"),
        "{err}"
    );
    let err = e.step(&[0, 16, 0], 0, None).unwrap_err();
    assert!(err.to_string().contains("entry 1 is 16"), "{err}");
    let err = e.step(&[0, 0, 0], 4, None).unwrap_err();
    assert_eq!(err.agent, "user");
    assert!(err.to_string().contains("Discrete(4)"), "{err}");
    let err = e.step(&[0, 0, 0], -1, None).unwrap_err();
    assert_eq!(err.agent, "user");
    assert!(e.step_user(0).is_err(), "user before interface");
    assert!(e.step_motor(&[0.5, 0.5, 0.5]).is_err());
    assert_eq!(before, (obs(&e, Agent::User), obs(&e, Agent::Interface)));
    assert_eq!(e.info().n_actions, 0);
    assert!(build("character_creation", &[("bogus".into(), Value::Int(1))]).is_err());
    assert!(
        build(
            "character_creation",
            &[("alpha".into(), Value::Str("x".into()))]
        )
        .is_err()
    );
    assert!(build("nope", &[]).is_err());
    let (t, mut c) = build("character_creation", &[]).unwrap();
    c.user.alpha = f64::NAN;
    assert!(Env::new(t, c).is_err());
}

#[test]
fn interface_observation_holds_the_touched_history_not_the_goal() {
    let mut e = env(&[
        ("endpoint_noise", Value::Bool(false)),
        ("stack_size", Value::Int(3)),
    ]);
    e.reset(Some(11), Some(5));
    let n_el = 16;
    let base = 2 + 15 + 45;
    assert_eq!(e.obs_dim(Agent::Interface), base + 3 * n_el);
    let mut touched = Vec::new();
    for slot in [0i64, 3, 1, 3] {
        let el = e.task().slot_element(slot as usize).unwrap();
        e.step(&[0, 0, 0], slot, None).unwrap();
        touched.insert(0, el);
    }
    let o = obs(&e, Agent::Interface);
    for (j, &el) in touched.iter().take(3).enumerate() {
        let row = &o[base + j * n_el..base + (j + 1) * n_el];
        assert_eq!(row.iter().sum::<f32>(), 1.0);
        assert_eq!(row[el], 1.0, "stack row {j}");
    }
}

#[test]
fn same_seed_same_episode_different_seed_different() {
    let run = |seed| {
        let mut e = env(&[]);
        e.reset(Some(seed), None);
        let mut rng = Rng::new(seed);
        let mut trace = Vec::new();
        for _ in 0..60 {
            if e.phase() == Phase::Done {
                e.reset(None, None);
            }
            let a = [
                rng.below(16) as u32,
                rng.below(16) as u32,
                rng.below(16) as u32,
            ];
            e.step(&a, rng.below(4) as i64, None).unwrap();
            trace.extend(obs(&e, Agent::User));
            trace.push(e.reward(Agent::User) as f32);
        }
        trace
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

struct Bufs {
    obs: Vec<f32>,
    ri: Vec<f32>,
    ru: Vec<f32>,
    rm: Vec<f32>,
    te: Vec<bool>,
    tr: Vec<bool>,
    na: Vec<u32>,
    tt: Vec<f32>,
    su: Vec<bool>,
}

impl Bufs {
    fn new(v: &VecEnv) -> Self {
        let n = v.len();
        let m = if v.learned_motor() { n } else { 0 };
        Self {
            obs: Vec::new(),
            ri: vec![0.0; n],
            ru: vec![0.0; n],
            rm: vec![0.0; m],
            te: vec![false; n],
            tr: vec![false; n],
            na: vec![0; n],
            tt: vec![0.0; n],
            su: vec![false; n],
        }
    }
    /// Buffers for a call that writes `agent`'s observations; stale values are left in `obs`
    /// on purpose (obs_zeroed = false must clear them).
    fn out(&mut self, v: &VecEnv, agent: Agent) -> BatchOut<'_> {
        self.obs.resize(v.len() * v.obs_dims()[agent.index()], 0.7);
        BatchOut {
            obs: &mut self.obs,
            obs_zeroed: false,
            reward_interface: &mut self.ri,
            reward_user: &mut self.ru,
            reward_motor: &mut self.rm,
            terminated: &mut self.te,
            truncated: &mut self.tr,
            n_actions: &mut self.na,
            task_time: &mut self.tt,
            success: &mut self.su,
        }
    }
}

#[test]
fn vec_env_matches_single_envs_and_autoresets() {
    let (t, c) = build("character_creation", &[]).unwrap();
    let n = 8;
    let mut v = VecEnv::new(t.clone(), c, n).unwrap();
    let mut b = Bufs::new(&v);
    v.reset(Some(42), &mut b.out(&v, Agent::Interface)).unwrap();
    // The documented seed derivation: one splitmix64 draw for the sampler, then one per env.
    let mut sm = 42u64;
    let _ = splitmix64(&mut sm);
    let mut singles: Vec<Env> = (0..n)
        .map(|_| {
            let mut e = Env::new(t.clone(), c).unwrap();
            e.reset(Some(splitmix64(&mut sm)), None);
            e
        })
        .collect();
    let dims = v.obs_dims();
    let mut ia = vec![0i64; n * 3];
    let mut ua = vec![0i64; n];
    let mut finished = 0;
    for step in 0..400 {
        let turn = v.turn();
        assert_eq!(
            turn,
            if step % 2 == 0 {
                Agent::Interface
            } else {
                Agent::User
            }
        );
        v.sample_actions(&mut ia, &mut ua, &mut []);
        // Only the acting agent's slice is read; the other may be empty.
        let next = v.next_turn();
        assert_ne!(next, turn);
        let mut out = b.out(&v, next);
        match turn {
            Agent::Interface => v.step(&ia, &[], &[], &mut out).unwrap(),
            _ => v.step(&[], &ua, &[], &mut out).unwrap(),
        }
        assert_eq!(v.turn(), next);
        let d = dims[next.index()];
        for (i, e) in singles.iter_mut().enumerate() {
            if turn == Agent::Interface {
                let a: Vec<u32> = ia[i * 3..i * 3 + 3].iter().map(|&x| x as u32).collect();
                e.step_interface(&a).unwrap();
                assert_eq!(b.ru[i], 0.0);
            } else {
                e.step_user(ua[i]).unwrap();
                assert_eq!(b.ru[i], e.reward(Agent::User) as f32);
                assert_eq!(b.ri[i], e.reward(Agent::Interface) as f32);
            }
            assert_eq!(b.te[i], e.terminated());
            assert_eq!(b.tr[i], e.truncated());
            assert_eq!(b.na[i], e.info().n_actions);
            if e.phase() == Phase::Done {
                finished += 1;
                e.reset(None, None);
            }
            assert_eq!(&b.obs[i * d..(i + 1) * d], &obs(e, next)[..]);
        }
    }
    assert!(finished > 10, "{finished}");
    // Invalid batch: nothing moves.
    assert_eq!(v.turn(), Agent::Interface);
    v.step(&ia, &[], &[], &mut b.out(&v, Agent::User)).unwrap();
    let mut before = vec![0.0; n * dims[1]];
    v.write_obs(Agent::User, &mut before).unwrap();
    ua[3] = 9;
    let err = v
        .step(&[], &ua, &[], &mut b.out(&v, Agent::Interface))
        .unwrap_err();
    assert_eq!(v.turn(), Agent::User);
    let mut after = vec![0.0; n * dims[1]];
    v.write_obs(Agent::User, &mut after).unwrap();
    assert_eq!(before, after);
    assert_eq!(err.env, 3);
    assert_eq!(err.error.agent, "user");
    assert!(
        v.step(&[], &ua[..5], &[], &mut b.out(&v, Agent::Interface))
            .is_err()
    );
    // A buffer for the wrong agent is rejected too.
    ua[3] = 0;
    assert!(v.step(&[], &ua, &[], &mut b.out(&v, Agent::User)).is_err());
}

#[test]
fn step_with_final_writes_the_terminal_observation_of_finished_envs_only() {
    let (t, c) = build("character_creation", &[]).unwrap();
    let n = 8;
    let mut v = VecEnv::new(t.clone(), c, n).unwrap();
    let mut twin = v.clone();
    let mut b = Bufs::new(&v);
    v.reset(Some(7), &mut b.out(&v, Agent::Interface)).unwrap();
    twin.reset(Some(7), &mut b.out(&twin, Agent::Interface))
        .unwrap();
    let d = v.obs_dims()[Agent::Interface.index()];
    let mut ia = vec![0i64; n * 3];
    let mut ua = vec![0i64; n];
    let mut finished = 0;
    for _ in 0..200 {
        v.sample_actions(&mut ia, &mut ua, &mut []);
        v.step(&ia, &[], &[], &mut b.out(&v, Agent::User)).unwrap();
        twin.step(&ia, &[], &[], &mut b.out(&twin, Agent::User))
            .unwrap();
        // The user's turn ends the cycle: before it, the twin's envs are in the state the
        // final observation must show.
        let mut before = vec![0f32; n * d];
        let mut fin = vec![-1f32; n * d];
        let mut twin_out = Bufs::new(&twin);
        twin_out.obs.resize(n * d, 0.0);
        for i in 0..n {
            let mut e = twin.envs()[i].clone();
            e.step_user(ua[i]).unwrap();
            e.write_obs(Agent::Interface, &mut before[i * d..(i + 1) * d]);
        }
        twin.step(&[], &ua, &[], &mut twin_out.out(&twin, Agent::Interface))
            .unwrap();
        v.step_with_final(
            &[],
            &ua,
            &[],
            &mut b.out(&v, Agent::Interface),
            Some((Agent::Interface, &mut fin)),
        )
        .unwrap();
        // The same step as without a final-observation buffer.
        assert_eq!(b.obs, twin_out.obs);
        for i in 0..n {
            let row = &fin[i * d..(i + 1) * d];
            if b.te[i] || b.tr[i] {
                finished += 1;
                assert_eq!(row, &before[i * d..(i + 1) * d]);
            } else {
                assert!(row.iter().all(|&x| x == -1.0));
            }
        }
    }
    assert!(finished > 10, "{finished}");
    // A final-observation buffer of the wrong length is rejected before anything moves.
    v.step(&ia, &[], &[], &mut b.out(&v, Agent::User)).unwrap();
    let mut short = vec![0f32; d];
    assert!(
        v.step_with_final(
            &[],
            &ua,
            &[],
            &mut b.out(&v, Agent::Interface),
            Some((Agent::Interface, &mut short)),
        )
        .is_err()
    );
    assert_eq!(v.turn(), Agent::User);
}

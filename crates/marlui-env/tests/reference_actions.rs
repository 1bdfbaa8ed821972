//! `VecEnv::reference_actions`: the batched reference policies play, per environment, the
//! episode `policies::run_episode` plays on a single `Env` with the same seed.

use marlui_env::config::{Value, build};
use marlui_env::policies::run_episode;
use marlui_env::rng::{Rng, splitmix64};
use marlui_env::{Agent, AnyTask, BatchOut, Env, InterfacePolicy, VecEnv};

fn params(p: &[(&str, Value)]) -> Vec<(String, Value)> {
    p.iter()
        .map(|(k, v)| ((*k).to_string(), v.clone()))
        .collect()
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
    fn out(&mut self, v: &VecEnv, agent: Agent) -> BatchOut<'_> {
        self.obs.resize(v.len() * v.obs_dims()[agent.index()], 0.0);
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

/// Per environment `(n_actions, success, task_time)` of the first episode after
/// `reset(Some(seed))`, played by `reference_actions` + `step`.
fn play_batched(
    task: &str,
    p: &[(&str, Value)],
    n: usize,
    seed: u64,
    policy: InterfacePolicy,
) -> Vec<(u32, bool, f32)> {
    let (t, c) = build(task, &params(p)).unwrap();
    let mut v = VecEnv::new(t, c, n).unwrap();
    let mut b = Bufs::new(&v);
    v.reset(Some(seed), &mut b.out(&v, Agent::Interface))
        .unwrap();
    let l = v.interface_len();
    let m = if v.learned_motor() { 3 * n } else { 0 };
    let (mut ia, mut ua, mut ma) = (vec![0i64; n * l], vec![0i64; n], vec![0f32; m]);
    let mut first: Vec<Option<(u32, bool, f32)>> = vec![None; n];
    for _ in 0..100_000 {
        if first.iter().all(Option::is_some) {
            break;
        }
        v.reference_actions(policy, &mut ia, &mut ua, &mut ma)
            .unwrap();
        let next = v.next_turn();
        v.step(&ia, &ua, &ma, &mut b.out(&v, next)).unwrap();
        for (i, f) in first.iter_mut().enumerate() {
            if f.is_none() && (b.te[i] || b.tr[i]) {
                *f = Some((b.na[i], b.su[i], b.tt[i]));
            }
        }
    }
    first.into_iter().map(Option::unwrap).collect()
}

/// The same with single environments seeded as `VecEnv::reset(Some(seed))` documents.
fn play_single(
    task: &str,
    p: &[(&str, Value)],
    n: usize,
    seed: u64,
    policy: InterfacePolicy,
) -> Vec<(u32, bool, f32)> {
    let (t, c) = build(task, &params(p)).unwrap();
    let mut sm = seed;
    let _ = splitmix64(&mut sm);
    let mut rng = Rng::new(0);
    (0..n)
        .map(|_| {
            let mut e = Env::new(t.clone(), c).unwrap();
            e.reset(Some(splitmix64(&mut sm)), None);
            let info = run_episode(&mut e, policy, &mut rng).unwrap();
            (info.n_actions, info.success, info.task_time as f32)
        })
        .collect()
}

#[test]
fn batched_reference_policies_match_run_episode_on_single_envs() {
    let tasks = [
        "character_creation",
        "photo_menu",
        "number_entry",
        "block_building",
        "out_of_reach",
    ];
    for task in tasks {
        for noise in [false, true] {
            for policy in [InterfacePolicy::Static, InterfacePolicy::Oracle] {
                let p = [("endpoint_noise", Value::Bool(noise))];
                let a = play_batched(task, &p, 24, 11, policy);
                let b = play_single(task, &p, 24, 11, policy);
                assert_eq!(a, b, "{task} noise={noise} {policy:?}");
            }
        }
    }
    // The learned motor level on a task that does not enable it by default.
    let p = [("learned_motor", Value::Bool(true))];
    for policy in [InterfacePolicy::Static, InterfacePolicy::Oracle] {
        let a = play_batched("character_creation", &p, 16, 3, policy);
        assert_eq!(a, play_single("character_creation", &p, 16, 3, policy));
    }
}

#[test]
fn batched_static_and_oracle_give_the_readme_counts_at_fixed_iad() {
    let n = 64;
    for k in 1..=5usize {
        let p = [
            ("endpoint_noise", Value::Bool(false)),
            ("iad", Value::Int(k as i64)),
        ];
        let oracle = play_batched(
            "character_creation",
            &p,
            n,
            100 + k as u64,
            InterfacePolicy::Oracle,
        );
        assert!(
            oracle.iter().all(|&(na, s, _)| s && na as usize == k),
            "{oracle:?}"
        );
        // Static: |D| + the page (= attribute, one page each in the default sizes) of the
        // last needed attribute; read D from single environments seeded the same way.
        let stat = play_batched(
            "character_creation",
            &p,
            n,
            100 + k as u64,
            InterfacePolicy::Static,
        );
        let (t, c) = build("character_creation", &params(&p)).unwrap();
        let mut sm = 100 + k as u64;
        let _ = splitmix64(&mut sm);
        for &(na, s, _) in &stat {
            let mut e = Env::new(t.clone(), c).unwrap();
            e.reset(Some(splitmix64(&mut sm)), None);
            let AnyTask::Character(ch) = e.task() else {
                unreachable!()
            };
            let diff: Vec<usize> = (0..5).filter(|&a| ch.goal()[a] != ch.input()[a]).collect();
            assert_eq!(diff.len(), k);
            assert!(s);
            assert_eq!(na as usize, k + diff.iter().max().unwrap());
        }
    }
}

#[test]
fn reference_actions_are_valid_and_random_uses_the_sampler() {
    let (t, c) = build("character_creation", &[]).unwrap();
    let n = 32;
    let mut v = VecEnv::new(t, c, n).unwrap();
    let mut b = Bufs::new(&v);
    v.reset(Some(5), &mut b.out(&v, Agent::Interface)).unwrap();
    let (mut ia, mut ua) = (vec![0i64; n * 3], vec![0i64; n]);
    v.reference_actions(InterfacePolicy::Random, &mut ia, &mut ua, &mut [])
        .unwrap();
    v.check_actions(&ia, &ua, &[]).unwrap();
    let first = ia.clone();
    v.reference_actions(InterfacePolicy::Random, &mut ia, &mut ua, &mut [])
        .unwrap();
    assert_ne!(first, ia, "the sampler advances");
    // Reseeding repeats the draws.
    v.reset(Some(5), &mut b.out(&v, Agent::Interface)).unwrap();
    v.reference_actions(InterfacePolicy::Random, &mut ia, &mut ua, &mut [])
        .unwrap();
    assert_eq!(first, ia);
    v.reference_actions(InterfacePolicy::Static, &mut ia, &mut ua, &mut [])
        .unwrap();
    assert!(ia.iter().all(|&x| x == 0));
    for (u, e) in ua.iter().zip(v.envs()) {
        assert_eq!(*u, e.scripted_user_action() as i64);
    }
}

#[test]
fn reference_actions_reject_wrong_buffer_lengths() {
    let (t, c) = build("character_creation", &[]).unwrap();
    let n = 4;
    let mut v = VecEnv::new(t, c, n).unwrap();
    let mut b = Bufs::new(&v);
    v.reset(Some(0), &mut b.out(&v, Agent::Interface)).unwrap();
    let s = InterfacePolicy::Static;
    let (mut ia, mut ua) = (vec![7i64; n * 3], vec![7i64; n]);
    assert!(
        v.reference_actions(s, &mut ia[..11], &mut ua, &mut [])
            .is_err()
    );
    assert!(
        v.reference_actions(s, &mut ia, &mut ua[..3], &mut [])
            .is_err()
    );
    assert!(
        v.reference_actions(s, &mut ia, &mut ua, &mut [0.0; 12])
            .is_err(),
        "no motor buffer without the learned level"
    );
    assert!(
        ia.iter().chain(&ua).all(|&x| x == 7),
        "nothing written on error"
    );
    let (t, c) = build("out_of_reach", &[]).unwrap();
    let mut v = VecEnv::new(t, c, n).unwrap();
    let (mut ia, mut ua) = (vec![0i64; n], vec![0i64; n]);
    assert!(v.reference_actions(s, &mut ia, &mut ua, &mut []).is_err());
    let mut ma = vec![0f32; 3 * n];
    v.reference_actions(s, &mut ia, &mut ua, &mut ma).unwrap();
}

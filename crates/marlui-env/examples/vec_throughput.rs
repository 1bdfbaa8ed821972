//! Rust-only throughput of `VecEnv::step` (reused buffers): the floor under the Python layer.
//! `cargo run --release -p marlui-env --example vec_throughput -- [num_envs] [seconds]`

use marlui_env::config::build;
use marlui_env::{BatchOut, VecEnv};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(Ok(4096), |s| s.parse())?;
    let secs: f64 = args.get(2).map_or(Ok(2.0), |s| s.parse())?;
    let (t, c) = build("character_creation", &[])?;
    let mut v = VecEnv::new(t, c, n)?;
    let [di, du, _] = v.obs_dims();
    let (mut oi, mut ou) = (vec![0f32; n * di], vec![0f32; n * du]);
    let mut turn_user = false;
    let (mut ri, mut ru) = (vec![0f32; n], vec![0f32; n]);
    let (mut te, mut tr, mut su) = (vec![false; n], vec![false; n], vec![false; n]);
    let (mut na, mut tt) = (vec![0u32; n], vec![0f32; n]);
    macro_rules! out {
        ($obs:expr) => {
            BatchOut {
                obs: $obs,
                obs_zeroed: false,
                reward_interface: &mut ri,
                reward_user: &mut ru,
                reward_motor: &mut [],
                terminated: &mut te,
                truncated: &mut tr,
                n_actions: &mut na,
                task_time: &mut tt,
                success: &mut su,
            }
        };
    }
    v.reset(Some(0), &mut out!(&mut oi))?;
    // A pool of 8 random action sets drawn before timing, cycled (as python/bench does).
    let pool: Vec<(Vec<i64>, Vec<i64>)> = (0..8)
        .map(|_| {
            let mut ia = vec![0i64; n * v.interface_len()];
            let mut ua = vec![0i64; n];
            v.sample_actions(&mut ia, &mut ua, &mut []);
            (ia, ua)
        })
        .collect();
    let t0 = Instant::now();
    let mut calls = 0u64;
    while t0.elapsed().as_secs_f64() < secs {
        for (ia, ua) in pool.iter().chain(&pool) {
            // Alternate turns: the interface's call writes user observations and vice versa.
            if turn_user {
                v.step(ia, ua, &[], &mut out!(&mut oi))?;
            } else {
                v.step(ia, ua, &[], &mut out!(&mut ou))?;
            }
            turn_user = !turn_user;
        }
        calls += 16;
    }
    let el = t0.elapsed().as_secs_f64();
    println!(
        "num_envs {n}: {:.2} M agent-steps/s ({:.1} ns per env-turn)",
        calls as f64 * n as f64 / el / 1e6,
        el * 1e9 / (calls as f64 * n as f64)
    );
    Ok(())
}

//! `magpen-experiments OUT_DIR [--participants N]`: the thesis's MagPen experiments in silico,
//! with simulated participants (one seed each) on the virtual MagPen.
//!
//! - Experiment 1: six shapes drawn with MPCC guidance and without (thesis Table "Mean
//!   accuracy").
//! - Experiment 2: the dog with dePENd* (open loop), time-dependent MPC and ours (thesis Table
//!   "Mean distances"), and the figure of d(pen, s(θ)) over time for one participant.
//! - Every controller × user profile × shape for one participant each (robustness).
//!
//! Writes `experiment1.md`, `experiment2.md`, `matrix.md`, `results.json` and PNG figures.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use cli_support::files::{FilePlan, write_output};
use magpen_lab::LabError;
use magpen_lab::eval::{self, EvalMetrics, EvalSetup};
use magpen_lab::plot::{Chart, PALETTE, Series};
use mpcc::controller::ControllerKind;
use mpcc::path::{Path, Shape};
use serde_json::json;
use sim::UserProfile;

/// The thesis's MagPen experiments in silico, with simulated participants (one seed each) on
/// the virtual MagPen: writes experiment1.md, experiment2.md, matrix.md, results.json and PNG
/// figures into OUT_DIR.
#[derive(Parser, Debug)]
#[command(name = "magpen-experiments", version)]
struct Args {
    /// Where the tables and figures go (created if missing; one with files in it needs
    /// `--force`).
    out_dir: PathBuf,
    /// Simulated participants per condition (seeds 1..=N).
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u64).range(2..))]
    participants: u64,
    /// Write into an OUT_DIR that has files in it (replacing the tables and figures of an
    /// earlier run); without it, such a directory is refused.
    #[arg(long)]
    force: bool,
}

#[derive(Clone, Copy)]
struct Job {
    shape: Shape,
    controller: ControllerKind,
    user: UserProfile,
    seed: u64,
}

/// Runs the jobs on two threads (the machine's cores); results in job order.
fn run_all(jobs: &[Job]) -> Result<Vec<EvalMetrics>, LabError> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(4);
    let mut out: Vec<Option<Result<EvalMetrics, LabError>>> =
        std::iter::repeat_with(|| None).take(jobs.len()).collect();
    std::thread::scope(|s| {
        let chunks: Vec<_> = out
            .chunks_mut(jobs.len().div_ceil(threads).max(1))
            .collect();
        let mut start = 0;
        for chunk in chunks {
            let n = chunk.len();
            let mine = &jobs[start..start + n];
            start += n;
            s.spawn(move || {
                for (slot, job) in chunk.iter_mut().zip(mine) {
                    let mut setup =
                        EvalSetup::new(Path::shape(job.shape), job.controller, job.user, job.seed);
                    setup.keep_trace = false;
                    *slot = Some(eval::run(&setup).map(|r| r.metrics).map_err(|source| {
                        LabError::Run {
                            what: format!(
                                "{} / {} / {} / {}",
                                job.shape.name(),
                                job.controller.name(),
                                job.user.name(),
                                job.seed
                            ),
                            source,
                        }
                    }));
                }
            });
        }
    });
    out.into_iter()
        .map(|r| {
            r.unwrap_or_else(|| {
                Err(LabError::Run {
                    what: "a job".into(),
                    source: eval::EvalError::Device("its thread ended before running it"),
                })
            })
        })
        .collect()
}

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

fn metrics_json(job: &Job, m: &EvalMetrics) -> serde_json::Value {
    json!({
        "shape": job.shape.name(), "controller": job.controller.name(),
        "user": job.user.name(), "seed": job.seed,
        "pen_path_mm": m.pen_path_mm, "pen_setpoint_mm": m.pen_setpoint_mm,
        "pen_magnet_mm": m.pen_magnet_mm, "progress": m.progress,
        "solve_ms_median": m.solve_ms_median, "solve_ms_p99": m.solve_ms_p99,
        "solve_failures": m.solve_failures, "duration_s": m.duration_s,
        "max_command_ratio": m.max_command_ratio,
    })
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args.out_dir, args.participants, args.force) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("magpen-experiments: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Writes `bytes` to `out/name` (as `name.partial`, renamed when complete). The directory as a
/// whole was checked at the start (`--force` for one with files in it), so each file replaces
/// what a previous run left.
fn save(out: &std::path::Path, name: &str, bytes: &[u8]) -> Result<(), LabError> {
    Ok(write_output("OUT_DIR", &out.join(name), true, bytes)?)
}

fn run(out: &std::path::Path, participants: u64, force: bool) -> Result<(), LabError> {
    // Before anything runs: an output directory with files in it is kept unless --force.
    FilePlan::new(force)
        .output_directory("OUT_DIR", out)
        .check()?;
    std::fs::create_dir_all(out).map_err(LabError::write(out))?;
    let seeds: Vec<u64> = (1..=participants).collect();
    let mut all_json = Vec::new();

    // Experiment 1.
    let mut jobs = Vec::new();
    for shape in Shape::ALL {
        for controller in [ControllerKind::Mpcc, ControllerKind::None] {
            for &seed in &seeds {
                jobs.push(Job {
                    shape,
                    controller,
                    user: UserProfile::Steady,
                    seed,
                });
            }
        }
    }
    let results = run_all(&jobs)?;
    let mut md = format!(
        "# Experiment 1 in silico: accuracy with and without guidance\n\n\
         Mean distance pen → path (mm; both resampled equidistantly), mean ± SD over {participants} \
         simulated participants (steady profile). Thesis values (12 people) in brackets.\n\n\
         | shape | with MPCC | without | ratio | thesis with | thesis without |\n|---|---|---|---|---|---|\n"
    );
    let thesis = [
        (Shape::Circle, 2.19, 4.26),
        (Shape::Line, 1.18, 1.03),
        (Shape::Spiral, 2.55, 4.38),
        (Shape::Sinus, 2.53, 5.08),
        (Shape::Dog, 2.31, 3.81),
        (Shape::Ellipse, 2.40, 3.84),
    ];
    for shape in Shape::ALL {
        let pick = |c: ControllerKind| -> Vec<f64> {
            jobs.iter()
                .zip(&results)
                .filter(|(j, _)| j.shape == shape && j.controller == c)
                .map(|(_, m)| m.pen_path_mm)
                .collect()
        };
        let (w, ws) = mean_sd(&pick(ControllerKind::Mpcc));
        let (wo, wos) = mean_sd(&pick(ControllerKind::None));
        let (_, tw, two) =
            thesis
                .iter()
                .copied()
                .find(|t| t.0 == shape)
                .unwrap_or((shape, f64::NAN, f64::NAN));
        let _ = writeln!(
            md,
            "| {} | {w:.2} ± {ws:.2} | {wo:.2} ± {wos:.2} | {:.2} | {tw:.2} | {two:.2} |",
            shape.name(),
            w / wo
        );
    }
    save(out, "experiment1.md", md.as_bytes())?;
    all_json.extend(jobs.iter().zip(&results).map(|(j, m)| metrics_json(j, m)));

    // Experiment 2.
    let controllers = [
        ControllerKind::OpenLoop,
        ControllerKind::Mpc,
        ControllerKind::Mpcc,
    ];
    let mut jobs = Vec::new();
    for controller in controllers {
        for &seed in &seeds {
            jobs.push(Job {
                shape: Shape::Dog,
                controller,
                user: UserProfile::Steady,
                seed,
            });
        }
    }
    let results = run_all(&jobs)?;
    let mut md = format!(
        "# Experiment 2 in silico: control strategies on the dog\n\n\
         Mean distances (mm), mean ± SD over {participants} simulated participants (steady \
         profile, each at their own speed; the timed controllers run at the median speed). \
         Thesis values (12 people) in brackets.\n\n\
         | controller | pen–path | d(pen, s(θ)) | pen–magnet |\n|---|---|---|---|\n"
    );
    let thesis2 = [
        ("(4.1 ± 0.7)", "(38.0 ± 56.9)", "(38.2 ± 25.1)"),
        ("(3.9 ± 1.3)", "(45.0 ± 50.8)", "(8.6 ± 1.6)"),
        ("(2.0 ± 0.6)", "(6.2 ± 0.8)", "(4.6 ± 0.9)"),
    ];
    for (c, t) in controllers.iter().zip(thesis2) {
        let rows: Vec<&EvalMetrics> = jobs
            .iter()
            .zip(&results)
            .filter(|(j, _)| j.controller == *c)
            .map(|(_, m)| m)
            .collect();
        let col = |f: &dyn Fn(&EvalMetrics) -> f64| {
            mean_sd(&rows.iter().map(|m| f(m)).collect::<Vec<_>>())
        };
        let (a, asd) = col(&|m| m.pen_path_mm);
        let (b, bsd) = col(&|m| m.pen_setpoint_mm.unwrap_or(f64::NAN));
        let (d, dsd) = col(&|m| m.pen_magnet_mm);
        let name = match c {
            ControllerKind::OpenLoop => "dePENd* (open-loop)",
            ControllerKind::Mpc => "MPC",
            _ => "ours (MPCC)",
        };
        let _ = writeln!(
            md,
            "| {name} | {a:.2} ± {asd:.2} {} | {b:.1} ± {bsd:.1} {} | {d:.1} ± {dsd:.1} {} |",
            t.0, t.1, t.2
        );
    }
    save(out, "experiment2.md", md.as_bytes())?;
    all_json.extend(jobs.iter().zip(&results).map(|(j, m)| metrics_json(j, m)));

    // The figure: d(pen, s(θ)) over time for a typical participant (the one whose speed is
    // the median distance from the timed controllers' speed), and the three drawings.
    let mut by_offset: Vec<u64> = seeds.clone();
    by_offset.sort_by(|a, b| {
        let off = |s: u64| {
            (eval::participant_speed(s) / eval::USER_SPEED_MEDIAN)
                .ln()
                .abs()
        };
        off(*a).total_cmp(&off(*b))
    });
    let typical = by_offset[by_offset.len() / 2];
    let speed_mm = eval::participant_speed(typical) * 1e3;
    let mut series = Vec::new();
    for (k, c) in controllers.iter().enumerate() {
        let setup = EvalSetup::new(Path::shape(Shape::Dog), *c, UserProfile::Steady, typical);
        let r = eval::run(&setup).map_err(|source| LabError::Run {
            what: format!("dog / {} / steady / {typical}", c.name()),
            source,
        })?;
        series.push(Series {
            label: c.name().into(),
            color: PALETTE[k],
            points: r
                .trace
                .iter()
                .map(|t| (t.time, t.pen_setpoint.map_or(f64::NAN, |d| d * 1e3)))
                .collect(),
            width: 2,
        });
        let name = format!("experiment2_dog_{}.png", c.name());
        let chart = r.drawing(format!(
            "dog, {}, participant {typical} ({speed_mm:.0} mm/s)",
            c.name()
        ));
        save(
            out,
            &name,
            &chart.png().map_err(LabError::write(out.join(&name)))?,
        )?;
    }
    let name = "experiment2_setpoint_distance.png";
    let chart = Chart {
        title: format!("d(pen, s(theta)), dog, participant {typical} ({speed_mm:.0} mm/s)"),
        x_label: "time (s)".into(),
        y_label: "d (mm)".into(),
        series,
        equal_aspect: false,
        size: (1000, 500),
    };
    save(
        out,
        name,
        &chart.png().map_err(LabError::write(out.join(name)))?,
    )?;

    // Every controller on every shape and user profile.
    let mut jobs = Vec::new();
    for shape in Shape::ALL {
        for user in UserProfile::ALL {
            for controller in ControllerKind::ALL {
                jobs.push(Job {
                    shape,
                    controller,
                    user,
                    seed: 1,
                });
            }
        }
    }
    let results = run_all(&jobs)?;
    let mut md = String::from(
        "# Every controller × user profile × shape (participant 1)\n\n\
         pen–path / d(pen, s(θ)) / pen–magnet in mm; progress in %; `-` where a controller has \
         no set-point. Solve failures and limit violations are counted in results.json (all \
         zero unless noted).\n\n| shape | user |",
    );
    for c in ControllerKind::ALL {
        let _ = write!(md, " {} |", c.name());
    }
    md.push_str("\n|---|---|");
    for _ in ControllerKind::ALL {
        md.push_str("---|");
    }
    md.push('\n');
    let mut notes = Vec::new();
    for shape in Shape::ALL {
        for user in UserProfile::ALL {
            let _ = write!(md, "| {} | {} |", shape.name(), user.name());
            for c in ControllerKind::ALL {
                let Some((_, m)) = jobs
                    .iter()
                    .zip(&results)
                    .find(|(j, _)| j.shape == shape && j.user == user && j.controller == c)
                else {
                    continue;
                };
                let set = m
                    .pen_setpoint_mm
                    .map_or("-".to_owned(), |v| format!("{v:.1}"));
                let _ = write!(
                    md,
                    " {:.2} / {set} / {:.1} ({:.0}%) |",
                    m.pen_path_mm,
                    m.pen_magnet_mm,
                    m.progress * 100.0
                );
                if m.solve_failures > 0 || m.max_command_ratio > 1.0 + 1e-12 {
                    notes.push(format!(
                        "{} / {} / {}: {} solve failures, max command ratio {:.3}",
                        shape.name(),
                        user.name(),
                        c.name(),
                        m.solve_failures,
                        m.max_command_ratio
                    ));
                }
            }
            md.push('\n');
        }
    }
    if !notes.is_empty() {
        md.push_str("\nNotes:\n");
        for n in notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    save(out, "matrix.md", md.as_bytes())?;
    all_json.extend(jobs.iter().zip(&results).map(|(j, m)| metrics_json(j, m)));

    let doc = json!({ "participants": participants, "runs": all_json });
    let text = serde_json::to_string_pretty(&doc)? + "\n";
    save(out, "results.json", text.as_bytes())?;
    Ok(())
}

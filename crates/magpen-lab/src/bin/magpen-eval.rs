//! `magpen-eval`: one MagPen stroke in silico — a controller guiding a simulated user on the
//! virtual MagPen — and its figures as JSON (and optionally a plot and the trace).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{ArgGroup, Parser};
use cli_support::files::{FilePlan, write_output};
use magpen_lab::LabError;
use magpen_lab::eval::{self, EvalSetup};
use mpcc::controller::ControllerKind;
use mpcc::path::{Path, Shape};
use serde_json::json;
use sim::UserProfile;

/// One MagPen stroke in silico: a controller guides a simulated participant on the virtual
/// MagPen; prints (or writes) the figures as JSON.
#[derive(Parser, Debug)]
#[command(name = "magpen-eval", version)]
#[command(group(ArgGroup::new("reference").required(true).args(["path", "shape"])))]
struct Args {
    /// Reference from a CSV (x,y in m per row, MagPen frame) or an SVG file (first <path>,
    /// centred on the stage).
    #[arg(long, value_name = "FILE")]
    path: Option<PathBuf>,
    /// Metres per SVG user unit (one unit = 1 mm by default).
    #[arg(long, default_value_t = 1e-3, value_parser = positive)]
    svg_scale: f64,
    /// One of the thesis's shapes: circle | line | spiral | sinus | ellipse | dog.
    #[arg(long, value_name = "NAME")]
    shape: Option<Shape>,
    /// mpcc | mpc | open-loop | pd | none.
    #[arg(long, default_value = "mpcc")]
    controller: ControllerKind,
    /// The simulated user: steady | variable | pausing | deviating.
    #[arg(long, default_value = "steady")]
    user: UserProfile,
    /// Seed of the simulated user and digitizer.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the figures to this file (default: print them).
    #[arg(long, value_name = "OUT.json")]
    json: Option<PathBuf>,
    /// Plot the reference, the drawn stroke and the magnet track (PNG).
    #[arg(long, value_name = "OUT.png")]
    plot: Option<PathBuf>,
    /// Every control step as CSV: t, pen, magnet, set-point, intensity, solve time.
    #[arg(long, value_name = "OUT.csv")]
    trace: Option<PathBuf>,
    /// Replace existing output files (without it, an existing output is refused; an output
    /// that is also the `--path` input is refused in any case).
    #[arg(long)]
    force: bool,
}

/// A finite number > 0.
fn positive(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v > 0.0)
        .ok_or_else(|| format!("`{s}` is not a positive number"))
}

impl Args {
    /// The reference and how to name it.
    fn reference(&self) -> Result<(Path, String), LabError> {
        match (&self.path, self.shape) {
            (Some(file), _) => Path::load_reference(file, self.svg_scale)
                .map(|p| (p, file.display().to_string()))
                .map_err(|source| LabError::Reference {
                    file: file.clone(),
                    source,
                }),
            (None, Some(s)) => Ok((Path::shape(s), s.name().to_owned())),
            // clap requires one of the two.
            (None, None) => Ok((Path::shape(Shape::Dog), Shape::Dog.name().to_owned())),
        }
    }
}

fn run(args: &Args) -> Result<(), LabError> {
    // Before anything is read: no output may destroy the input or an existing file.
    FilePlan::new(args.force)
        .input("--path", args.path.as_deref())
        .output("--json", args.json.as_deref())
        .output("--plot", args.plot.as_deref())
        .output("--trace", args.trace.as_deref())
        .check()?;
    let (path, source) = args.reference()?;
    let setup = EvalSetup::new(path, args.controller, args.user, args.seed);
    let result = eval::run(&setup).map_err(|source| LabError::Run {
        what: "the stroke".into(),
        source,
    })?;
    let m = &result.metrics;
    let report = json!({
        "reference": source,
        "reference_length_mm": setup.path.length() * 1e3,
        "controller": args.controller.name(),
        "user": args.user.name(),
        "seed": args.seed,
        "pen_path_mm": m.pen_path_mm,
        "pen_setpoint_mm": m.pen_setpoint_mm,
        "pen_magnet_mm": m.pen_magnet_mm,
        "progress": m.progress,
        "solve_ms_median": m.solve_ms_median,
        "solve_ms_p99": m.solve_ms_p99,
        "solve_failures": m.solve_failures,
        "steps": m.steps,
        "duration_s": m.duration_s,
        "max_command_ratio": m.max_command_ratio,
    });
    let text = serde_json::to_string_pretty(&report)?;
    match &args.json {
        Some(file) => write_output("--json", file, args.force, (text + "\n").as_bytes())?,
        None => println!("{text}"),
    }
    if let Some(file) = &args.plot {
        let chart = result.drawing(format!(
            "{} / {} / {} user, seed {}",
            source,
            args.controller.name(),
            args.user.name(),
            args.seed
        ));
        let png = chart.png().map_err(LabError::write(file))?;
        write_output("--plot", file, args.force, &png)?;
    }
    if let Some(file) = &args.trace {
        let mut csv = String::from(
            "t_s,pen_x_m,pen_y_m,magnet_x_m,magnet_y_m,setpoint_x_m,setpoint_y_m,pen_setpoint_m,intensity,solve_s\n",
        );
        let opt = |v: Option<f64>| v.map(|x| format!("{x:.9}")).unwrap_or_default();
        for t in &result.trace {
            csv.push_str(&format!(
                "{:.4},{:.7},{:.7},{:.7},{:.7},{},{},{},{:.4},{}\n",
                t.time,
                t.pen.x,
                t.pen.y,
                t.magnet.x,
                t.magnet.y,
                opt(t.setpoint.map(|s| s.x)),
                opt(t.setpoint.map(|s| s.y)),
                opt(t.pen_setpoint),
                t.intensity,
                opt(t.solve_time),
            ));
        }
        write_output("--trace", file, args.force, csv.as_bytes())?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("magpen-eval: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

//! `inflink train`: fit every estimator to recordings with truth and write a model file.

use anyhow::{Context, bail};
use clap::Args;
use inflink::estimate::TrainParams;
use inflink::estimate::dataset::Dataset;
use inflink::estimate::model::{Model, TrainOptions};
use inflink::outfile::OutputFile;
use std::io::Write;
use std::path::PathBuf;

/// Train the estimators on recordings with ground truth.
///
/// Runs every frame of the recordings through vision, calibrates the paper's empirical rule
/// (Algorithm 1) for each segmentation variant, and trains the paper's networks (NN 1D,
/// NN MD and, for stereo recordings, NN Stereo) as MATLAB's fitnet/trainlm does: one tanh
/// hidden layer, Levenberg-Marquardt, a random 70/15/15 division, early stopping after 6
/// validation failures, for each hidden size from 1 to --hidden-max with --restarts runs
/// each, keeping the network of the lowest validation error. The same seed gives the same
/// model.
///
/// Examples:
///   inflink sim random --frames 1000 --seed 101 --max-depth 0 -o train.mcap
///   inflink train train.mcap -o model.json
///   inflink eval test.mcap --model model.json
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct TrainArgs {
    /// Recordings with ground truth (all of one camera and link).
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
    /// The model file to write.
    #[arg(short, long)]
    output: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
    /// Seed of the data divisions and network initialisations.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Largest hidden layer tried (from 1).
    #[arg(long, default_value_t = 10)]
    hidden_max: usize,
    /// Trainings per hidden size, each with its own division and start.
    #[arg(long, default_value_t = 3)]
    restarts: usize,
    /// Most epochs per training.
    #[arg(long, default_value_t = 1000)]
    epochs: usize,
    /// Fraction of samples for validation (and the same again for the test subset).
    #[arg(long, default_value_t = 0.15)]
    val_ratio: f64,
    /// CLAHE before Otsu, for every recording: auto (on, clip 40, for LED-lit recordings), off,
    /// or a clip limit; as for `replay` and `features`.
    #[arg(long, default_value = "auto", value_parser = super::replay::parse_clahe_arg)]
    clahe: inflink::estimate::dataset::ClaheChoice,
    /// Print the training report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    if a.hidden_max == 0 || a.restarts == 0 {
        bail!("--hidden-max and --restarts must be at least 1");
    }
    if !(0.0..0.5).contains(&a.val_ratio) {
        bail!("--val-ratio {}: must be in [0, 0.5)", a.val_ratio);
    }
    let started = std::time::Instant::now();
    let bar = super::counter("reading and segmenting", "frames");
    let ds = Dataset::load(&a.recordings, a.clahe, &mut || bar.inc(1))?;
    bar.finish_and_clear();
    // Damaged files still give their frames before the damage; the damage is said.
    for p in &ds.problems {
        eprintln!("warning: {p}");
    }
    let options = TrainOptions {
        seed: a.seed,
        hidden_max: a.hidden_max,
        restarts: a.restarts,
        params: TrainParams {
            epochs: a.epochs,
            val_ratio: a.val_ratio,
            test_ratio: a.val_ratio,
            ..TrainParams::default()
        },
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let bar = super::progress(Model::trainings(&ds, &options) as u64, "training");
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} trainings, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let model = Model::train(&ds, &options, &|| bar.inc(1)).map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    let mut out = OutputFile::create(&a.output, a.force)?;
    serde_json::to_writer(std::io::BufWriter::new(out.file()), &model)
        .with_context(|| format!("{}: writing", a.output.display()))?;
    out.file().flush()?;
    out.commit()?;
    let seconds = started.elapsed().as_secs_f64();
    if a.json {
        let v = serde_json::json!({
            "model": a.output,
            "frames": ds.frames.len(),
            "seconds": seconds,
            "nets": model.nets.iter().map(|t| {
                let best = t.runs.iter().min_by(|x, y| x.val_mse.total_cmp(&y.val_mse));
                serde_json::json!({"net": t.net.name(), "hidden": t.mlp.hidden, "best": best, "runs": t.runs})
            }).collect::<Vec<_>>(),
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    outln!(
        "trained on {} frames of {} recording(s) in {:.1} s -> {}",
        ds.frames.len(),
        a.recordings.len(),
        seconds,
        a.output.display()
    );
    for t in &model.nets {
        let best = t
            .runs
            .iter()
            .filter(|r| r.hidden == t.mlp.hidden)
            .min_by(|x, y| x.val_mse.total_cmp(&y.val_mse))
            .expect("a run of the chosen size");
        outln!(
            "  {:<10} {} hidden, validation RMSE {:.3e} m, test {:.3e} m, {} epochs (stopped by: {})",
            t.net.name(),
            t.mlp.hidden,
            best.val_mse.sqrt(),
            best.test_mse.sqrt(),
            best.epochs,
            super::name_of(&best.stop)
        );
    }
    Ok(())
}

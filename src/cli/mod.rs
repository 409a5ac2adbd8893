//! Command-line interface: one binary, one subcommand per job.

mod adapt;
mod bench;
mod calibrate;
mod eval;
mod excite;
mod mcu_emulator;
mod plant;
mod reference;
mod run;
mod serve;
mod signals;
mod synth;
mod sysid;
mod train;

use anyhow::Context;
use clap::{Args, Parser, Subcommand, ValueEnum};
use smagrip::control::{ControllerKind, ControllerSettings};
use smagrip::controllers::ControllerFactory;
use smagrip::dqn::inference::{BackendRequest, DqnModel, init_runtime};
use smagrip::plant::PlantParams;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "smagrip",
    version,
    about = "Temperature control for SMA-spring grippers: DQN, PID and bang-bang on a simulated plant or the real MCU"
)]
pub struct Cli {
    #[command(flatten)]
    pub log: LogArgs,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Args, Debug)]
pub struct LogArgs {
    /// Log format on stderr.
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Human, env = "SMAGRIP_LOG_FORMAT")]
    pub log_format: LogFormat,
    /// Log filter (tracing EnvFilter syntax), e.g. `info` or `smagrip=debug`; default
    /// `info,ort=warn` (ONNX Runtime's own session log is dozens of lines at info).
    #[arg(
        long,
        global = true,
        default_value = "info,ort=warn",
        env = "SMAGRIP_LOG"
    )]
    pub log: String,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum LogFormat {
    Human,
    Json,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run the daemon: control loop, REST + WebSocket API, metrics, persistence.
    Serve(serve::ServeArgs),
    /// Emulate the gripper's MCU (proto/README.md) on a pseudo-terminal, on the shared plant model.
    McuEmulator(mcu_emulator::McuEmulatorArgs),
    /// Print the OpenAPI document of the daemon's API.
    Openapi,
    /// Print a generated reference page (docs/api-reference.md, docs/config.md).
    Reference {
        #[command(subcommand)]
        what: reference::Reference,
    },
    /// Run the paper's evaluation protocol on the simulator (lockstep, seconds).
    Eval(eval::EvalArgs),
    /// Train the DQN in the simulator and export it as ONNX with its model card.
    Train(train::TrainArgs),
    /// Run the control loop on the simulated plant and record the run.
    Run(run::RunArgs),
    /// Compute h (fan off / fan on) from a constant-power recording (the paper's Eq. 3).
    Calibrate(calibrate::CalibrateArgs),
    /// Measure latencies that need percentiles (DQN inference).
    Bench(bench::BenchArgs),
    /// Show the effective plant file and what follows from it.
    Plant(plant::PlantArgs),
    /// Find where a real recording and the model differ, name the missing physics, model it.
    Sysid(sysid::SysidArgs),
    /// Record a session of a simulated gripper with concealed physics (the proof data for sysid).
    Synth(synth::SynthArgs),
    /// From a recording to a controller for that gripper: sysid, train the DQN on the improved
    /// plant, compare old DQN, new DQN, PID and MPC on it, write model + report.
    Adapt(adapt::AdaptArgs),
    /// Write the experiment (setpoints and open-loop holds) that would identify what a sysid
    /// report could not; play it with `smagrip run --schedule`.
    Excite(excite::ExciteArgs),
}

/// `--plant FILE`, shared by every subcommand that simulates.
#[derive(Args, Debug, Clone)]
pub struct PlantArg {
    /// Plant file (TOML); default: the compiled-in nominal plant (models/plant-nominal.toml).
    #[arg(long, value_name = "FILE", env = "SMAGRIP_PLANT")]
    pub plant: Option<PathBuf>,
}

impl PlantArg {
    pub fn load(&self) -> anyhow::Result<PlantParams> {
        Ok(PlantParams::load_or_nominal(self.plant.as_deref())?)
    }
}

/// `--controller KIND` and everything needed to build it, shared by every
/// subcommand that controls.
#[derive(Args, Debug, Clone)]
pub struct ControllerArg {
    /// dqn (the shipped model by default), pid, bangbang or mpc (model-predictive, on the
    /// `--plant` model).
    #[arg(long, value_enum, default_value_t = ControllerKind::Dqn)]
    pub controller: ControllerKind,
    /// TOML with `[pid]` and `[bangbang]` tables (see docs/controllers.md); default: built-in tuning.
    #[arg(long, value_name = "FILE")]
    pub controller_config: Option<PathBuf>,
    #[command(flatten)]
    pub model: ModelArg,
}

/// Where the DQN model comes from and what runs it.
#[derive(Args, Debug, Clone)]
pub struct ModelArg {
    /// ONNX model trained by `smagrip train`; default: the embedded models/dqn.onnx.
    #[arg(long, value_name = "FILE", env = "SMAGRIP_MODEL")]
    pub model: Option<PathBuf>,
    /// Inference engine: ONNX Runtime when its library is found (auto), or force one.
    #[arg(long, value_enum, default_value_t = InferenceChoice::Auto, env = "SMAGRIP_INFERENCE")]
    pub inference: InferenceChoice,
    /// ONNX Runtime shared library (libonnxruntime.so.*); also SMAGRIP_ONNXRUNTIME_LIB or ORT_DYLIB_PATH.
    #[arg(long, value_name = "PATH")]
    pub onnxruntime_lib: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InferenceChoice {
    Auto,
    Tract,
    Onnxruntime,
}

impl ModelArg {
    /// Initialise the inference backend and load the model.
    pub fn load(&self) -> anyhow::Result<DqnModel> {
        let request = match self.inference {
            InferenceChoice::Auto => BackendRequest::Auto {
                onnxruntime_lib: self.onnxruntime_lib.clone(),
            },
            InferenceChoice::Tract => BackendRequest::Tract,
            InferenceChoice::Onnxruntime => BackendRequest::OnnxRuntime {
                lib: self.onnxruntime_lib.clone(),
            },
        };
        init_runtime(&request)?;
        Ok(DqnModel::load_or_embedded(self.model.as_deref())?)
    }
}

impl ControllerArg {
    /// The controller tuning of `--controller-config` (defaults without it), checked.
    pub fn settings(&self) -> anyhow::Result<ControllerSettings> {
        let settings: ControllerSettings = match &self.controller_config {
            None => ControllerSettings::default(),
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                toml::from_str(&text)
                    .with_context(|| format!("parsing controller config {}", path.display()))?
            }
        };
        settings.validate().map_err(anyhow::Error::msg)?;
        Ok(settings)
    }

    /// The controller factory, with the DQN model loaded when the DQN is asked
    /// for; the MPC predicts with `model_plant`.
    pub fn factory(&self, model_plant: &PlantParams) -> anyhow::Result<ControllerFactory> {
        let dqn = if self.controller == ControllerKind::Dqn {
            Some(self.model.load()?)
        } else {
            None
        };
        let settings = self.settings()?;
        Ok(ControllerFactory::new(settings, dqn).with_model_plant(model_plant.clone()))
    }
}

/// The recordings `sysid` and `adapt` take: `--recording`, the optional
/// `--holdout` and every `--experiment`, in the order given.
pub struct RecordingArgs {
    pub recording: smagrip::recording::Recording,
    pub holdout: Option<smagrip::recording::Recording>,
    pub experiments: Vec<smagrip::recording::Recording>,
}

impl RecordingArgs {
    pub fn read(
        recording: &std::path::Path,
        holdout: Option<&std::path::Path>,
        experiments: &[PathBuf],
    ) -> anyhow::Result<RecordingArgs> {
        let read = |p: &std::path::Path| {
            smagrip::recording::Recording::read_path(p)
                .with_context(|| format!("reading {}", p.display()))
        };
        Ok(RecordingArgs {
            recording: read(recording)?,
            holdout: holdout.map(read).transpose()?,
            experiments: experiments
                .iter()
                .map(|p| read(p))
                .collect::<anyhow::Result<_>>()?,
        })
    }

    /// The analysis's view of them.
    pub fn as_recordings(&self) -> smagrip::sysid::Recordings<'_> {
        smagrip::sysid::Recordings {
            session: &self.recording,
            holdout: self.holdout.as_ref(),
            experiments: &self.experiments,
        }
    }
}

/// `--config FILE --episodes N --seed S`, shared by every subcommand that trains.
#[derive(Args, Debug, Clone)]
pub struct TrainingArg {
    /// Hyperparameters as TOML (the `TrainConfig` fields; docs/training.md); fields left out,
    /// inside tables too, keep the values of the set-up being trained (the shipped model's, the
    /// paper's with `--observation paper`, adapt's for adapt). Flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Training seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

impl TrainingArg {
    /// The file's configuration (else `default()`), with the flags applied.
    pub fn resolve(
        &self,
        default: impl FnOnce() -> smagrip::dqn::train::TrainConfig,
    ) -> anyhow::Result<smagrip::dqn::train::TrainConfig> {
        let mut cfg = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                smagrip::dqn::train::TrainConfig::from_toml_over(&default(), &text)
                    .with_context(|| format!("parsing training config {}", path.display()))?
            }
            None => default(),
        };
        if let Some(n) = self.episodes {
            cfg.episodes = n;
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        anyhow::ensure!(cfg.episodes > 0, "--episodes must be at least 1");
        Ok(cfg)
    }
}

pub fn init_logging(args: &LogArgs) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_new(&args.log).unwrap_or_else(|_| EnvFilter::new("info"));
    // Colour only for a terminal: a log redirected to a file gets no escape codes.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr);
    match args.log_format {
        LogFormat::Human => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Serve(a) => serve::run(a),
        Command::McuEmulator(a) => mcu_emulator::run(a),
        Command::Openapi => {
            print!("{}", smagrip::server::openapi::openapi_json());
            Ok(())
        }
        Command::Reference { what } => {
            print!("{}", reference::run(&what));
            Ok(())
        }
        Command::Eval(a) => eval::run(a),
        Command::Run(a) => run::run(a),
        Command::Train(a) => train::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Plant(a) => plant::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Sysid(a) => sysid::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Adapt(a) => adapt::run(a),
        Command::Excite(a) => excite::run(a),
    }
}

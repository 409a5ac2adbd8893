//! DQN inference through `ort`, on one of two backends chosen once per process:
//!
//! - **ONNX Runtime** itself, loaded at run time from a shared library
//!   (`libonnxruntime.so.*`, which ships inside PyPI's `onnxruntime` wheel;
//!   `deploy/fetch-onnxruntime.sh` extracts it). Its path comes from
//!   `--onnxruntime-lib`, `SMAGRIP_ONNXRUNTIME_LIB` or `ORT_DYLIB_PATH`; without
//!   one, `auto` looks where the fetch script and the image put it
//!   ([`discover_library`]): `target/onnxruntime/` beside the binary of a
//!   `cargo build`, the working directory's `target/onnxruntime/`,
//!   `/opt/onnxruntime/lib`, `/usr/local/lib`, `/usr/lib`.
//! - **ort-tract**, the pure-Rust tract engine behind the same `ort` API: the
//!   zero-setup fallback, so a fresh build runs the DQN with no native library.
//!
//! `ort` keeps one global API table, so the backend is fixed at the first
//! [`init_runtime`]; the choice is logged and reported by
//! [`runtime_backend`] for the status endpoint and metrics.

use super::card::{CARD_KEY, ModelCard};
use super::network::greedy;
use super::observation::{self, FeatureBuilder, ObservationSpec};
use super::onnx::{INPUT_NAME, OUTPUT_NAME, read_input_width, read_metadata};
use crate::actions::{ACTION_COUNT, Action};
use crate::control::{Controller, ControllerKind, DqnConfig, Observation, Reference, SetpointTrim};
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::TensorRef;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The shipped default model, trained by `smagrip train` (see docs/training.md).
pub const EMBEDDED_MODEL: &[u8] = include_bytes!("../../models/dqn.onnx");

/// Which engine runs the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum InferenceBackend {
    #[serde(rename = "onnxruntime")]
    OnnxRuntime,
    Tract,
}

impl InferenceBackend {
    pub fn as_str(self) -> &'static str {
        match self {
            InferenceBackend::OnnxRuntime => "onnxruntime",
            InferenceBackend::Tract => "tract",
        }
    }
}

impl std::fmt::Display for InferenceBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What the user asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BackendRequest {
    /// ONNX Runtime if its library can be found and loaded, else tract.
    Auto {
        onnxruntime_lib: Option<PathBuf>,
    },
    /// ONNX Runtime or an error.
    OnnxRuntime {
        lib: Option<PathBuf>,
    },
    Tract,
}

/// Why inference cannot run.
#[derive(Debug, thiserror::Error)]
pub enum InferenceError {
    #[error(
        "no ONNX Runtime library given: pass --onnxruntime-lib or set SMAGRIP_ONNXRUNTIME_LIB (deploy/fetch-onnxruntime.sh fetches one)"
    )]
    NoLibrary,
    #[error("cannot load ONNX Runtime from {path}: {reason}")]
    Load { path: String, reason: String },
    #[error("the inference backend is already {active}; it is chosen once per process")]
    AlreadyChosen { active: InferenceBackend },
    #[error("cannot read model {path}: {source}")]
    ModelIo {
        path: String,
        source: std::io::Error,
    },
    #[error("model is not a valid smagrip DQN: {0}")]
    BadModel(String),
    #[error(transparent)]
    Ort(#[from] ort::Error),
}

struct Runtime {
    backend: InferenceBackend,
    env: ort::environment::Environment,
}

static RUNTIME: OnceLock<Runtime> = OnceLock::new();

/// The backend in use, if one was chosen.
pub fn runtime_backend() -> Option<InferenceBackend> {
    RUNTIME.get().map(|r| r.backend)
}

fn library_from_env() -> Option<PathBuf> {
    ["SMAGRIP_ONNXRUNTIME_LIB", "ORT_DYLIB_PATH"]
        .iter()
        .filter_map(std::env::var_os)
        .find(|v| !v.is_empty())
        .map(PathBuf::from)
}

/// Where `auto` looks for `libonnxruntime.so.*` when no path is given.
pub fn library_search_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    // target/release/smagrip → target/onnxruntime (deploy/fetch-onnxruntime.sh's default).
    if let Some(profile_dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        dirs.push(profile_dir.join("../onnxruntime"));
    }
    dirs.push(PathBuf::from("target/onnxruntime"));
    for d in ["/opt/onnxruntime/lib", "/usr/local/lib", "/usr/lib"] {
        dirs.push(PathBuf::from(d));
    }
    dirs
}

/// The newest `libonnxruntime.so.<version>` (or `libonnxruntime.so`) in the first of
/// `dirs` that has one.
pub fn discover_library(dirs: &[PathBuf]) -> Option<PathBuf> {
    let version_of = |name: &str| -> Option<Vec<u64>> {
        let v = name.strip_prefix("libonnxruntime.so")?;
        let v = v.strip_prefix('.').unwrap_or(v);
        v.split('.')
            .filter(|p| !p.is_empty())
            .map(|p| p.parse().ok())
            .collect()
    };
    dirs.iter().find_map(|dir| {
        std::fs::read_dir(dir)
            .ok()?
            .filter_map(Result::ok)
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                Some((version_of(&name)?, e.path()))
            })
            .max()
            .map(|(_, path)| path)
    })
}

/// Load ONNX Runtime's C API from a shared library and hand it to `ort`.
fn load_onnxruntime(path: &Path) -> Result<(), InferenceError> {
    let fail = |reason: String| InferenceError::Load {
        path: path.display().to_string(),
        reason,
    };
    // SAFETY: loading a shared library runs its initialisers; the library is
    // ONNX Runtime, named explicitly by the operator.
    let lib = unsafe { libloading::Library::new(path) }.map_err(|e| fail(e.to_string()))?;
    // SAFETY: `OrtGetApiBase` has this signature in every ONNX Runtime release.
    let api = unsafe {
        let get_base: libloading::Symbol<unsafe extern "C" fn() -> *const ort::sys::OrtApiBase> =
            lib.get(b"OrtGetApiBase")
                .map_err(|e| fail(format!("not an ONNX Runtime library: {e}")))?;
        let base = get_base();
        if base.is_null() {
            return Err(fail("OrtGetApiBase returned null".into()));
        }
        let version = std::ffi::CStr::from_ptr(((*base).GetVersionString)())
            .to_string_lossy()
            .into_owned();
        let api = ((*base).GetApi)(ort::sys::ORT_API_VERSION);
        if api.is_null() {
            return Err(fail(format!(
                "ONNX Runtime {version} does not provide API version {} (need ≥ 1.{})",
                ort::sys::ORT_API_VERSION,
                ort::sys::ORT_API_VERSION
            )));
        }
        tracing::info!(path = %path.display(), version, "loaded ONNX Runtime");
        (*api).clone()
    };
    // The API table points into the library: it must stay loaded for the process.
    std::mem::forget(lib);
    ort::set_api(api);
    Ok(())
}

/// Serialises first-time initialisation: ort allows one environment per process.
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Choose and initialise the inference backend (once per process; safe to call
/// from several threads at once).
pub fn init_runtime(request: &BackendRequest) -> Result<InferenceBackend, InferenceError> {
    let _guard = INIT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(r) = RUNTIME.get() {
        let wanted = match request {
            BackendRequest::Tract => Some(InferenceBackend::Tract),
            BackendRequest::OnnxRuntime { .. } => Some(InferenceBackend::OnnxRuntime),
            BackendRequest::Auto { .. } => None,
        };
        return match wanted {
            Some(w) if w != r.backend => Err(InferenceError::AlreadyChosen { active: r.backend }),
            _ => Ok(r.backend),
        };
    }
    let backend = match request {
        BackendRequest::Tract => {
            ort::set_api(ort_tract::api());
            InferenceBackend::Tract
        }
        BackendRequest::OnnxRuntime { lib } => {
            let path = lib
                .clone()
                .or_else(library_from_env)
                .ok_or(InferenceError::NoLibrary)?;
            load_onnxruntime(&path)?;
            InferenceBackend::OnnxRuntime
        }
        BackendRequest::Auto { onnxruntime_lib } => {
            let dirs = library_search_dirs();
            let found = onnxruntime_lib
                .clone()
                .or_else(library_from_env)
                .or_else(|| discover_library(&dirs));
            match found {
                Some(path) => match load_onnxruntime(&path) {
                    Ok(()) => InferenceBackend::OnnxRuntime,
                    Err(e) => {
                        tracing::warn!("{e}; falling back to tract");
                        ort::set_api(ort_tract::api());
                        InferenceBackend::Tract
                    }
                },
                None => {
                    tracing::warn!(
                        "ONNX Runtime not found (looked in {}): the DQN runs on ort-tract; for ONNX Runtime run deploy/fetch-onnxruntime.sh (found in target/onnxruntime) or set SMAGRIP_ONNXRUNTIME_LIB",
                        dirs.iter()
                            .map(|d| d.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                    ort::set_api(ort_tract::api());
                    InferenceBackend::Tract
                }
            }
        }
    };
    let env = ort::init().with_name("smagrip").build()?;
    let runtime = RUNTIME.get_or_init(|| Runtime { backend, env });
    tracing::info!(backend = %runtime.backend, "DQN inference backend ready");
    Ok(runtime.backend)
}

/// A loaded, validated DQN model: its bytes and card.
#[derive(Debug, Clone)]
pub struct DqnModel {
    bytes: std::sync::Arc<Vec<u8>>,
    card: ModelCard,
    source: String,
}

impl DqnModel {
    /// The model compiled into the binary.
    pub fn embedded() -> Result<DqnModel, InferenceError> {
        DqnModel::from_bytes(EMBEDDED_MODEL.to_vec(), "<embedded models/dqn.onnx>")
    }

    pub fn load(path: &Path) -> Result<DqnModel, InferenceError> {
        let bytes = std::fs::read(path).map_err(|source| InferenceError::ModelIo {
            path: path.display().to_string(),
            source,
        })?;
        DqnModel::from_bytes(bytes, &path.display().to_string())
    }

    /// `path` if given, else the embedded model.
    pub fn load_or_embedded(path: Option<&Path>) -> Result<DqnModel, InferenceError> {
        match path {
            Some(p) => DqnModel::load(p),
            None => DqnModel::embedded(),
        }
    }

    pub fn from_bytes(bytes: Vec<u8>, source: &str) -> Result<DqnModel, InferenceError> {
        let bad = |why: String| InferenceError::BadModel(format!("{source}: {why}"));
        let meta = read_metadata(&bytes).map_err(|e| bad(format!("not an ONNX protobuf ({e})")))?;
        let card_json = meta
            .iter()
            .find(|(k, _)| k == CARD_KEY)
            .map(|(_, v)| v.as_str())
            .ok_or_else(|| bad(format!("no `{CARD_KEY}` metadata (not trained by smagrip)")))?;
        let raw: serde_json::Value = serde_json::from_str(card_json)
            .map_err(|e| bad(format!("unreadable model card: {e}")))?;
        if let Some(kind) = raw.pointer("/observation/kind").and_then(|k| k.as_str())
            && !observation::KINDS.contains(&kind)
        {
            return Err(bad(format!(
                "it was trained on observation `{kind}`, which this build of smagrip does not know \
                 (it knows {}); use a smagrip that does, or a model trained for one of these",
                observation::KINDS.join(", ")
            )));
        }
        let card: ModelCard =
            serde_json::from_value(raw).map_err(|e| bad(format!("unreadable model card: {e}")))?;
        card.observation
            .validate()
            .map_err(|e| bad(format!("invalid observation in the model card: {e}")))?;
        let width =
            read_input_width(&bytes).map_err(|e| bad(format!("not an ONNX protobuf ({e})")))?;
        let dim = card.observation.dim();
        if width.is_some_and(|w| w != dim) {
            return Err(bad(format!(
                "its input has {} values but its observation `{}` has {dim}",
                width.unwrap_or(0),
                card.observation.name()
            )));
        }
        if !card.matches_current_definitions() {
            tracing::warn!(
                source,
                "model card's state/reward definitions differ from this build's; retrain the model"
            );
        }
        Ok(DqnModel {
            bytes: std::sync::Arc::new(bytes),
            card,
            source: source.to_owned(),
        })
    }

    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// The ONNX file's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    pub fn source(&self) -> &str {
        &self.source
    }

    /// A new inference session on the process's backend.
    pub fn session(&self) -> Result<DqnSession, InferenceError> {
        let runtime = RUNTIME.get().ok_or(InferenceError::BadModel(
            "inference backend not initialised (call init_runtime first)".into(),
        ))?;
        let session = Session::builder(&runtime.env)?
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(ort::Error::from)?
            .with_intra_threads(1)
            .map_err(ort::Error::from)?
            .commit_from_memory(&self.bytes)?;
        Ok(DqnSession {
            session,
            backend: runtime.backend,
            dim: self.card.observation.dim(),
        })
    }

    /// What the model sees.
    pub fn observation(&self) -> ObservationSpec {
        self.card.observation
    }

    /// A controller for the engine: the network, with the reference and the
    /// integral trim of `cfg` around it (both 0: the network alone).
    pub fn controller(&self, cfg: DqnConfig) -> Result<DqnController, InferenceError> {
        Ok(DqnController {
            session: self.session()?,
            features: self.card.observation.builder(self.card.state_scaling),
            input: Vec::with_capacity(self.card.observation.dim()),
            reference: Reference::new(cfg.reference_time_s),
            trim: SetpointTrim::new(cfg.trim()),
        })
    }
}

/// One ONNX session.
pub struct DqnSession {
    session: Session,
    backend: InferenceBackend,
    /// Input width.
    dim: usize,
}

impl DqnSession {
    pub fn backend(&self) -> InferenceBackend {
        self.backend
    }

    /// The model's input width.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Q-values for a batch of states, given flat (`dim` values per state).
    pub fn q_values_batch(
        &mut self,
        flat: &[f32],
    ) -> Result<Vec<[f32; ACTION_COUNT]>, InferenceError> {
        if self.dim == 0 || !flat.len().is_multiple_of(self.dim) {
            return Err(InferenceError::BadModel(format!(
                "{} input values are not whole states of {}",
                flat.len(),
                self.dim
            )));
        }
        let batch = flat.len() / self.dim;
        let input = TensorRef::from_array_view(([batch, self.dim], flat))?;
        let outputs = self.session.run(ort::inputs![INPUT_NAME => input])?;
        let (shape, data) = outputs[OUTPUT_NAME].try_extract_tensor::<f32>()?;
        if shape.len() != 2 || shape[1] != ACTION_COUNT as i64 || data.len() != batch * ACTION_COUNT
        {
            return Err(InferenceError::BadModel(format!(
                "q_values has shape {shape:?}"
            )));
        }
        Ok(data
            .chunks_exact(ACTION_COUNT)
            .map(|c| {
                let mut q = [0f32; ACTION_COUNT];
                q.copy_from_slice(c);
                q
            })
            .collect())
    }

    pub fn q_values(&mut self, state: &[f32]) -> Result<[f32; ACTION_COUNT], InferenceError> {
        let mut batch = self.q_values_batch(state)?;
        batch
            .pop()
            .ok_or_else(|| InferenceError::BadModel("empty output".into()))
    }
}

/// The DQN as a [`Controller`]: greedy on the network's Q-values, the error
/// it sees taken against a target that is the setpoint moved by two things:
/// after a setpoint change, the [`Reference`] path from the reading to the
/// setpoint (so the network does not heat at full duty until a lagging
/// reading arrives), and the integral trim ([`SetpointTrim`]): the network's
/// limit cycle holds the reading a few tenths of a degree off the setpoint,
/// and the trim moves the target until the reading's mean sits on it.
pub struct DqnController {
    session: DqnSession,
    features: FeatureBuilder,
    /// Reused input buffer (no allocation per decision).
    input: Vec<f32>,
    reference: Reference,
    trim: SetpointTrim,
}

impl DqnController {
    pub fn backend(&self) -> InferenceBackend {
        self.session.backend()
    }
}

impl Controller for DqnController {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Dqn
    }

    fn decide(&mut self, obs: &Observation) -> Action {
        let reference_c = self.reference.update(obs.setpoint_c, obs.temp_c, obs.dt_s);
        let trim_c = self.trim.update(obs.setpoint_c, obs.temp_c, obs.dt_s);
        // Only the error moves: the setpoint input (and the observation's
        // reset of its integral on a setpoint change) stays the operator's.
        let aimed = Observation {
            error_c: obs.error_c + reference_c + trim_c,
            ..*obs
        };
        self.features.features_into(&aimed, &mut self.input);
        match self.session.q_values(&self.input) {
            Ok(q) => Action::from_index(greedy(&q)).unwrap_or(Action::OFF),
            Err(e) => {
                // The supervisor still guards the plant; heater off is the conservative answer.
                tracing::error!("DQN inference failed, heater off this tick: {e}");
                Action::OFF
            }
        }
    }

    fn reset(&mut self) {
        self.features.reset();
        self.reference.reset();
        self.trim.reset();
    }

    fn take_over(&mut self, _obs: &Observation, previous: Action) {
        self.features.seed(previous);
        self.reference.reset();
        self.trim.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discovery_takes_the_newest_library_of_the_first_directory_that_has_one() {
        let empty = tempfile::tempdir().unwrap();
        let a = tempfile::tempdir().unwrap();
        let b = tempfile::tempdir().unwrap();
        for name in [
            "libonnxruntime.so.1.9.0",
            "libonnxruntime.so.1.24.4",
            "libonnxruntime.so.1.24.10",
            "libonnxruntime_providers_shared.so",
            "README",
        ] {
            std::fs::write(a.path().join(name), b"").unwrap();
        }
        std::fs::write(b.path().join("libonnxruntime.so"), b"").unwrap();
        let dirs = vec![
            empty.path().to_path_buf(),
            PathBuf::from("/nonexistent/onnxruntime"),
            a.path().to_path_buf(),
            b.path().to_path_buf(),
        ];
        assert_eq!(
            discover_library(&dirs),
            Some(a.path().join("libonnxruntime.so.1.24.10"))
        );
        assert_eq!(
            discover_library(&dirs[3..]),
            Some(b.path().join("libonnxruntime.so"))
        );
        assert_eq!(discover_library(&dirs[..2]), None);
    }
}

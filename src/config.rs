//! The daemon's TOML configuration: parsed, then validated into typed settings.
//!
//! `config/inflink.toml` is the commented default. Unknown keys are refused (so a typo is
//! never silently ignored), and every value is checked at start; an error names the key, the
//! value and what is allowed.

use crate::daemon::{FrameWait, ServerOptions};
use crate::estimate::dataset::ClaheChoice;
use crate::source::SourceSpec;
use crate::source::spec::LiveOptions;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Why the configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The file is not valid TOML, or has unknown keys or wrongly typed values.
    #[error("{path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A value is out of range.
    #[error("{path}: {key} = {value}: {allowed}")]
    Value {
        /// The file.
        path: PathBuf,
        /// The key, as `section.key`.
        key: &'static str,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawSource {
    spec: String,
    realtime: bool,
    #[serde(rename = "loop")]
    looping: bool,
    frame_timeout_ms: u64,
    calibration: String,
}

impl Default for RawSource {
    fn default() -> Self {
        Self {
            spec: "usb".into(),
            realtime: true,
            looping: false,
            frame_timeout_ms: 1000,
            calibration: String::new(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawSocket {
    path: String,
    mode: String,
    group: String,
    max_clients: u64,
    queue_bytes: u64,
    drop_limit: u64,
    stall_timeout_s: f64,
}

impl Default for RawSocket {
    fn default() -> Self {
        Self {
            path: "/run/inflink/inflink.sock".into(),
            mode: "0660".into(),
            group: String::new(),
            max_clients: 64,
            queue_bytes: 65536,
            drop_limit: 1000,
            stall_timeout_s: 10.0,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawPipeline {
    model: String,
    clahe: toml::Value,
    frame_slots: u64,
    parallel_eyes: bool,
    wait: String,
}

impl Default for RawPipeline {
    fn default() -> Self {
        Self {
            model: String::new(),
            clahe: toml::Value::String("auto".into()),
            frame_slots: 8,
            parallel_eyes: false,
            wait: "park".into(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawLog {
    level: String,
}

impl Default for RawLog {
    fn default() -> Self {
        Self {
            level: "info".into(),
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Raw {
    source: RawSource,
    socket: RawSocket,
    pipeline: RawPipeline,
    log: RawLog,
}

/// The socket settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SocketConfig {
    /// The socket file.
    pub path: PathBuf,
    /// Its file mode.
    pub mode: u32,
    /// Its group (a name or a numeric id), when not the daemon's own.
    pub group: Option<String>,
    /// Client limits.
    pub server: ServerOptions,
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct Config {
    /// The source.
    pub source: SourceSpec,
    /// What a live source needs.
    pub live: LiveOptions,
    /// The socket.
    pub socket: SocketConfig,
    /// The model file; `None` for the default model of the camera.
    pub model: Option<PathBuf>,
    /// CLAHE choice.
    pub clahe: ClaheChoice,
    /// Frame slots between capture and pipeline.
    pub frame_slots: usize,
    /// Process a stereo frame's eyes on two threads at once.
    pub parallel_eyes: bool,
    /// How the pipeline thread waits for the next frame.
    pub wait: FrameWait,
    /// Log filter (`error`, `warn`, `info`, `debug`, `trace`).
    pub log_level: String,
}

impl Default for Config {
    fn default() -> Self {
        Self::parse("", Path::new("(defaults)")).expect("the defaults are valid")
    }
}

/// The TOML parser's complaint in the file's terms: where it is, the `section.key` it is about
/// (the parser names only the line), and `u64`-style type names as the kind of value wanted.
fn syntax_message(text: &str, e: &toml::de::Error) -> String {
    let mut message = e.message().trim_end().to_string();
    for (rust, words) in [
        ("expected u64", "expected a whole number (without quotes)"),
        ("expected u32", "expected a whole number (without quotes)"),
        ("expected u16", "expected a whole number (without quotes)"),
        ("expected usize", "expected a whole number (without quotes)"),
        ("expected f64", "expected a number (without quotes)"),
        (
            "expected a boolean",
            "expected true or false (without quotes)",
        ),
    ] {
        message = message.replace(rust, words);
    }
    let Some(span) = e.span() else {
        return message;
    };
    let start = span.start.min(text.len());
    let line_no = text[..start].matches('\n').count() + 1;
    let line = text[..start].rsplit('\n').next().unwrap_or("").to_string()
        + text[start..].split('\n').next().unwrap_or("");
    let section = text[..start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && !l.starts_with("[["))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim());
    match line.split_once('=') {
        Some((key, _)) if !line.trim_start().starts_with('[') => {
            let key = key.trim();
            let key = section.map_or(key.to_string(), |s| format!("{s}.{key}"));
            format!("line {line_no}, {key}: {message}")
        }
        _ => format!("line {line_no}: {message}"),
    }
}

/// Parses a `clahe` value: `"auto"`, `"off"`, or a clip limit.
///
/// # Errors
/// The allowed values, for the caller's message.
pub fn parse_clahe(v: &str) -> Result<ClaheChoice, String> {
    match v {
        "auto" => Ok(None),
        "off" => Ok(Some(None)),
        n => n
            .parse::<f64>()
            .ok()
            .filter(|c| c.is_finite() && *c > 0.0 && *c <= 1000.0)
            .map(|c| Some(Some(c)))
            .ok_or_else(|| "\"auto\", \"off\", or a clip limit above 0 and at most 1000".into()),
    }
}

impl Config {
    /// Reads and validates a configuration file.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file and, for a bad value, the key.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            error: source,
        })?;
        Self::parse(&text, path)
    }

    /// Validates configuration text; `path` names it in errors.
    ///
    /// # Errors
    /// [`ConfigError`].
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let raw: Raw = toml::from_str(text).map_err(|e| ConfigError::Syntax {
            path: path.to_path_buf(),
            message: syntax_message(text, &e),
        })?;
        let bad = |key: &'static str, value: String, allowed: String| ConfigError::Value {
            path: path.to_path_buf(),
            key,
            value,
            allowed,
        };
        let mut source: SourceSpec = raw
            .source
            .spec
            .parse()
            .map_err(|e: crate::source::spec::SpecError| {
                bad("source.spec", format!("\"{}\"", raw.source.spec), e.problem + "; allowed: replay:PATH, sim[:SCENARIO][@FPS], usb[:VID:PID], v4l2[:DEVICE]")
            })?;
        if let SourceSpec::Replay { options, .. } = &mut source {
            options.realtime = raw.source.realtime;
            options.looping = raw.source.looping;
        }
        let ms = raw.source.frame_timeout_ms;
        // At most 2 s: a stall must be reported well inside the unit's 5 s watchdog, and a
        // stop must not wait long for a silent camera.
        if !(10..=2000).contains(&ms) {
            return Err(bad(
                "source.frame_timeout_ms",
                ms.to_string(),
                "between 10 and 2000 milliseconds".into(),
            ));
        }
        let mut live = LiveOptions {
            frame_timeout: Duration::from_millis(ms),
            ..LiveOptions::default()
        };
        if !raw.source.calibration.is_empty() {
            let (cal, geometry) =
                load_calibration(Path::new(&raw.source.calibration)).map_err(|e| {
                    bad(
                        "source.calibration",
                        format!("\"{}\"", raw.source.calibration),
                        e,
                    )
                })?;
            live.calibration = cal;
            if let Some(g) = geometry {
                live.geometry = g;
            }
        }
        let s = &raw.socket;
        // Unix socket paths are limited to 107 bytes, and the socket is bound under a
        // temporary name a few bytes longer before it is renamed into place.
        if s.path.is_empty() || s.path.len() > 90 {
            return Err(bad(
                "socket.path",
                format!("\"{}\"", s.path),
                "a file path of 1 to 90 bytes".into(),
            ));
        }
        let mode = u32::from_str_radix(s.mode.trim_start_matches("0o"), 8)
            .ok()
            .filter(|m| *m <= 0o777 && m & 0o600 == 0o600 && m & 0o007 == 0)
            .ok_or_else(|| {
                bad(
                    "socket.mode",
                    format!("\"{}\"", s.mode),
                    "an octal file mode with owner read and write and no access for others, such as \"0660\" or \"0600\"".into(),
                )
            })?;
        let range = |key: &'static str, v: u64, lo: u64, hi: u64, unit: &str| {
            if (lo..=hi).contains(&v) {
                Ok(v)
            } else {
                Err(bad(
                    key,
                    v.to_string(),
                    format!("between {lo} and {hi}{unit}"),
                ))
            }
        };
        let max_clients = range("socket.max_clients", s.max_clients, 1, 4096, "")?;
        let queue_bytes = range(
            "socket.queue_bytes",
            s.queue_bytes,
            4096,
            64 << 20,
            " bytes",
        )?;
        let drop_limit = range("socket.drop_limit", s.drop_limit, 1, 1 << 40, " states")?;
        if !(s.stall_timeout_s.is_finite()
            && s.stall_timeout_s > 0.0
            && s.stall_timeout_s <= 3600.0)
        {
            return Err(bad(
                "socket.stall_timeout_s",
                s.stall_timeout_s.to_string(),
                "above 0 and at most 3600 seconds".into(),
            ));
        }
        if !s.group.is_empty() {
            crate::daemon::socket::group_id(&s.group)
                .map_err(|e| bad("socket.group", format!("\"{}\"", s.group), e.to_string()))?;
        }
        let clahe = match &raw.pipeline.clahe {
            toml::Value::String(v) => parse_clahe(v),
            toml::Value::Float(f) => parse_clahe(&f.to_string()),
            toml::Value::Integer(i) => parse_clahe(&i.to_string()),
            _ => Err("\"auto\", \"off\", or a clip limit".into()),
        }
        .map_err(|allowed| bad("pipeline.clahe", value_text(&raw.pipeline.clahe), allowed))?;
        let frame_slots = range("pipeline.frame_slots", raw.pipeline.frame_slots, 2, 256, "")?;
        let wait = match raw.pipeline.wait.as_str() {
            "park" => FrameWait::Park,
            "spin" => FrameWait::Spin,
            other => {
                return Err(bad(
                    "pipeline.wait",
                    format!("\"{other}\""),
                    "\"park\" (sleep between frames) or \"spin\" (poll, holding a core)".into(),
                ));
            }
        };
        let level = raw.log.level.to_lowercase();
        if !["error", "warn", "info", "debug", "trace"].contains(&level.as_str()) {
            return Err(bad(
                "log.level",
                format!("\"{}\"", raw.log.level),
                "one of \"error\", \"warn\", \"info\", \"debug\", \"trace\"".into(),
            ));
        }
        Ok(Self {
            source,
            live,
            socket: SocketConfig {
                path: PathBuf::from(&s.path),
                mode,
                group: (!s.group.is_empty()).then(|| s.group.clone()),
                server: ServerOptions {
                    max_clients: max_clients as usize,
                    queue_bytes: queue_bytes as usize,
                    drop_limit,
                    stall_timeout: Duration::from_secs_f64(s.stall_timeout_s),
                },
            },
            model: (!raw.pipeline.model.is_empty()).then(|| PathBuf::from(&raw.pipeline.model)),
            clahe,
            frame_slots: frame_slots as usize,
            parallel_eyes: raw.pipeline.parallel_eyes,
            wait,
            log_level: level,
        })
    }
}

/// A TOML value as the user wrote it, roughly.
fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("\"{s}\""),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        _ => "(a table or array)".into(),
    }
}

/// A live camera's calibration: from a recording made with it (which also gives the link's
/// geometry) or from a JSON calibration file.
///
/// # Errors
/// What is wrong with the file, as text.
pub fn load_calibration(
    path: &Path,
) -> Result<
    (
        crate::camera::Calibration,
        Option<crate::geometry::LinkGeometry>,
    ),
    String,
> {
    if let Ok(r) = crate::recording::RecordingReader::open(path) {
        let h = r.header();
        return match h.calibration {
            Some(c) => Ok((c, h.geometry)),
            None => Err("the recording has no calibration".into()),
        };
    }
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    serde_json::from_str(&text)
        .map(|c| (c, None))
        .map_err(|e| format!("neither a recording nor a calibration JSON file ({e})"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        Config::parse(text, Path::new("t.toml"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn the_shipped_default_configuration_is_valid_and_matches_the_built_in_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/inflink.toml");
        let shipped = Config::load(&path).unwrap();
        let builtin = Config::default();
        assert_eq!(shipped.source, builtin.source);
        assert_eq!(shipped.socket, builtin.socket);
        assert_eq!(shipped.model, builtin.model);
        assert_eq!(shipped.clahe, builtin.clahe);
        assert_eq!(shipped.frame_slots, builtin.frame_slots);
        assert_eq!(shipped.parallel_eyes, builtin.parallel_eyes);
        assert_eq!(shipped.wait, builtin.wait);
        assert_eq!(shipped.log_level, builtin.log_level);
        assert_eq!(shipped.live.frame_timeout, builtin.live.frame_timeout);
    }

    #[test]
    fn bad_keys_and_values_are_named_with_what_is_allowed() {
        let e = err("[source]\nspce = \"usb\"\n");
        assert!(e.contains("spce") && e.contains("spec"), "{e}");
        let e = err("[sockett]\n");
        assert!(e.contains("sockett"), "{e}");
        let e = err("[socket]\nmode = \"0666\"\n");
        assert!(
            e.contains("socket.mode")
                && e.contains("\"0666\"")
                && e.contains("no access for others"),
            "{e}"
        );
        let e = err("[socket]\nmax_clients = 0\n");
        assert!(
            e.contains("socket.max_clients = 0") && e.contains("between 1 and 4096"),
            "{e}"
        );
        let e = err("[pipeline]\nclahe = \"maybe\"\n");
        assert!(e.contains("pipeline.clahe") && e.contains("\"off\""), "{e}");
        let e = err("[source]\nspec = \"sim:dance\"\n");
        assert!(e.contains("source.spec") && e.contains("dance"), "{e}");
        let e = err("[source]\nframe_timeout_ms = 5000\n");
        assert!(
            e.contains("source.frame_timeout_ms = 5000") && e.contains("2000"),
            "{e}"
        );
        let e = err(&format!("[socket]\npath = \"/{}\"\n", "x".repeat(100)));
        assert!(e.contains("socket.path") && e.contains("90 bytes"), "{e}");
        let e = err("[socket]\nmax_clients = \"64\"\n");
        assert!(
            e.contains("line 2, socket.max_clients") && e.contains("a whole number"),
            "{e}"
        );
        let e = err("[source]\nrealtime = 1\n");
        assert!(
            e.contains("line 2, source.realtime") && e.contains("true or false"),
            "{e}"
        );
        let e = err("[pipeline]\nwait = \"poll\"\n");
        assert!(
            e.contains("pipeline.wait = \"poll\"") && e.contains("\"park\" (sleep"),
            "{e}"
        );
        let e = err("[log]\nlevel = \"loud\"\n");
        assert!(e.contains("log.level") && e.contains("\"debug\""), "{e}");
        let e = err("[socket]\nmax_clients = \"many\"\n");
        assert!(e.contains("max_clients") && e.contains("line 2"), "{e}");
        let e = err("[socket]\ngroup = \"no-such-group-xyz\"\n");
        assert!(e.contains("socket.group"), "{e}");
    }

    #[test]
    fn values_are_carried_through() {
        let c = Config::parse(
            "[source]\nspec = \"replay:x.mcap\"\nrealtime = false\nloop = true\n[socket]\npath = \"/tmp/x.sock\"\nmode = \"0600\"\n[pipeline]\nclahe = 40\nwait = \"spin\"\n",
            Path::new("t.toml"),
        )
        .unwrap();
        match c.source {
            SourceSpec::Replay { path, options } => {
                assert_eq!(path, PathBuf::from("x.mcap"));
                assert!(!options.realtime && options.looping);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(c.socket.mode, 0o600);
        assert_eq!(c.clahe, Some(Some(40.0)));
        assert_eq!(c.wait, FrameWait::Spin);
        assert_eq!(Config::default().wait, FrameWait::Park);
    }
}

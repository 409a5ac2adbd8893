//! The canonical recording: one CSV row per control period.
//!
//! Every run (simulated or on hardware) writes this format so runs can be
//! replayed, compared, evaluated and fed to the mismatch tool:
//!
//! ```text
//! t_s,setpoint_c,action,duty_pct,fan,temp_c[,extra columns…]
//! ```
//!
//! - `t_s`: seconds since the start of the run, non-decreasing;
//! - `setpoint_c`: the commanded temperature, empty for open-loop rows;
//! - `action`: 0–11, empty when the actuation is not one of the twelve
//!   (the fan-on-with-heat rows of an Eq. 3 calibration run);
//! - `duty_pct`: 0–100, `fan`: 0/1 — the actuation applied *after* the sample;
//! - `temp_c`: the temperature as measured (may be `NaN`/`inf` on a sensor fault).
//!
//! Recognised extra columns are `ambient_c` and `true_temp_c` (simulation
//! only); readers ignore any other column and reject a malformed file with
//! the line number of the offending row.

use crate::actions::{Action, Actuation};
use std::io::{Read, Write};
use std::path::Path;

/// The canonical header, exactly.
pub const CANONICAL_HEADER: [&str; 6] =
    ["t_s", "setpoint_c", "action", "duty_pct", "fan", "temp_c"];

/// One control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordingRow {
    pub t_s: f64,
    pub setpoint_c: Option<f64>,
    pub action: Option<Action>,
    pub duty_pct: f64,
    pub fan: bool,
    pub temp_c: f64,
    /// Room temperature, when the recorder knew it.
    pub ambient_c: Option<f64>,
    /// The simulator's true spring temperature (not available on hardware).
    pub true_temp_c: Option<f64>,
}

impl RecordingRow {
    /// A row of an open-loop run: `action` applied from `t_s` on, the
    /// thermistor reading `temp_c`; no setpoint, room or true temperature.
    pub fn open_loop(t_s: f64, action: Action, temp_c: f64) -> RecordingRow {
        let a = action.actuation();
        RecordingRow {
            t_s,
            setpoint_c: None,
            action: Some(action),
            duty_pct: a.duty_pct,
            fan: a.fan,
            temp_c,
            ambient_c: None,
            true_temp_c: None,
        }
    }

    /// The actuation applied during this period.
    pub fn actuation(&self) -> Actuation {
        Actuation {
            duty_pct: self.duty_pct,
            fan: self.fan,
        }
    }
}

/// A recording that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot open recording {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("line {line}: {reason}")]
    Malformed { line: u64, reason: String },
    #[error(
        "recording header lacks the canonical column `{0}` (expected t_s,setpoint_c,action,duty_pct,fan,temp_c)"
    )]
    MissingColumn(&'static str),
    #[error("recording has no rows")]
    Empty,
}

/// A whole recording in memory.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    pub rows: Vec<RecordingRow>,
}

impl Recording {
    /// Read and validate a recording file.
    pub fn read_path(path: &Path) -> Result<Recording, RecordingError> {
        let file = std::fs::File::open(path).map_err(|source| RecordingError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Recording::read(std::io::BufReader::new(file))
    }

    /// Read and validate a recording from any reader.
    pub fn read<R: Read>(reader: R) -> Result<Recording, RecordingError> {
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(false)
            .trim(csv::Trim::All)
            .from_reader(reader);
        let header = csv.headers().map_err(|e| malformed_csv(&e, 1))?.clone();
        let index = |name: &'static str| header.iter().position(|h| h == name);
        let required = |name: &'static str| index(name).ok_or(RecordingError::MissingColumn(name));
        let cols = Columns {
            t_s: required("t_s")?,
            setpoint_c: required("setpoint_c")?,
            action: required("action")?,
            duty_pct: required("duty_pct")?,
            fan: required("fan")?,
            temp_c: required("temp_c")?,
            ambient_c: index("ambient_c"),
            true_temp_c: index("true_temp_c"),
        };

        let mut rows = Vec::new();
        let mut record = csv::StringRecord::new();
        let mut last_t = f64::NEG_INFINITY;
        loop {
            let more = csv
                .read_record(&mut record)
                .map_err(|e| malformed_csv(&e, 0))?;
            if !more {
                break;
            }
            let line = record.position().map_or(0, |p| p.line());
            let row = cols.parse(&record, line)?;
            if row.t_s < last_t {
                return Err(RecordingError::Malformed {
                    line,
                    reason: format!("t_s {} goes backwards (previous row {last_t})", row.t_s),
                });
            }
            last_t = row.t_s;
            rows.push(row);
        }
        if rows.is_empty() {
            return Err(RecordingError::Empty);
        }
        Ok(Recording { rows })
    }

    /// Write the whole recording to a file with the extra columns that any row carries.
    pub fn write_path(&self, path: &Path) -> std::io::Result<()> {
        let file = std::fs::File::create(path)?;
        let extras = ExtraColumns {
            ambient_c: self.rows.iter().any(|r| r.ambient_c.is_some()),
            true_temp_c: self.rows.iter().any(|r| r.true_temp_c.is_some()),
        };
        let mut w = RecordingWriter::new(std::io::BufWriter::new(file), extras)?;
        for row in &self.rows {
            w.write_row(row)?;
        }
        w.finish()
    }

    /// Control period, taken as the median spacing of `t_s`.
    pub fn period_s(&self) -> Option<f64> {
        let mut dts: Vec<f64> = self.rows.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
        if dts.is_empty() {
            return None;
        }
        dts.sort_by(f64::total_cmp);
        Some(dts[dts.len() / 2])
    }
}

fn malformed_csv(e: &csv::Error, fallback_line: u64) -> RecordingError {
    let line = e.position().map_or(fallback_line, |p| p.line());
    RecordingError::Malformed {
        line,
        reason: e.to_string(),
    }
}

struct Columns {
    t_s: usize,
    setpoint_c: usize,
    action: usize,
    duty_pct: usize,
    fan: usize,
    temp_c: usize,
    ambient_c: Option<usize>,
    true_temp_c: Option<usize>,
}

impl Columns {
    fn parse(&self, r: &csv::StringRecord, line: u64) -> Result<RecordingRow, RecordingError> {
        let bad = |reason: String| RecordingError::Malformed { line, reason };
        let field = |i: usize| r.get(i).unwrap_or("");
        let number = |name: &str, i: usize| -> Result<f64, RecordingError> {
            field(i)
                .parse::<f64>()
                .map_err(|_| bad(format!("`{name}` is not a number: {:?}", field(i))))
        };
        let optional = |name: &str, i: usize| -> Result<Option<f64>, RecordingError> {
            if field(i).is_empty() {
                Ok(None)
            } else {
                number(name, i).map(Some)
            }
        };

        let t_s = number("t_s", self.t_s)?;
        if !t_s.is_finite() {
            return Err(bad(format!("`t_s` must be finite, got {t_s}")));
        }
        let setpoint_c = optional("setpoint_c", self.setpoint_c)?;
        if setpoint_c.is_some_and(|s| !s.is_finite()) {
            return Err(bad("`setpoint_c` must be finite or empty".into()));
        }
        let action = match field(self.action) {
            "" => None,
            text => {
                let index: i64 = text
                    .parse()
                    .map_err(|_| bad(format!("`action` is not an integer: {text:?}")))?;
                Some(Action::try_from(index).map_err(|e| bad(format!("`action`: {e}")))?)
            }
        };
        let duty_pct = number("duty_pct", self.duty_pct)?;
        if !(0.0..=100.0).contains(&duty_pct) {
            return Err(bad(format!("`duty_pct` {duty_pct} is outside 0–100")));
        }
        let fan = match field(self.fan) {
            "0" => false,
            "1" => true,
            other => return Err(bad(format!("`fan` must be 0 or 1, got {other:?}"))),
        };
        if let Some(a) = action {
            let act = a.actuation();
            if act.duty_pct != duty_pct || act.fan != fan {
                return Err(bad(format!(
                    "`action` {} means duty {} % fan {}, but the row says duty {duty_pct} % fan {}",
                    a.index(),
                    act.duty_pct,
                    u8::from(act.fan),
                    u8::from(fan)
                )));
            }
        }
        let temp_c = number("temp_c", self.temp_c)?;
        let ambient_c = match self.ambient_c {
            Some(i) => optional("ambient_c", i)?,
            None => None,
        };
        let true_temp_c = match self.true_temp_c {
            Some(i) => optional("true_temp_c", i)?,
            None => None,
        };
        Ok(RecordingRow {
            t_s,
            setpoint_c,
            action,
            duty_pct,
            fan,
            temp_c,
            ambient_c,
            true_temp_c,
        })
    }
}

/// Which recognised extra columns a writer emits after the canonical six.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExtraColumns {
    pub ambient_c: bool,
    pub true_temp_c: bool,
}

/// Streams rows in the canonical format.
pub struct RecordingWriter<W: Write> {
    out: W,
    extras: ExtraColumns,
}

impl<W: Write> RecordingWriter<W> {
    /// Write the header and return a writer for the rows.
    pub fn new(mut out: W, extras: ExtraColumns) -> std::io::Result<Self> {
        let mut header = CANONICAL_HEADER.join(",");
        if extras.ambient_c {
            header.push_str(",ambient_c");
        }
        if extras.true_temp_c {
            header.push_str(",true_temp_c");
        }
        writeln!(out, "{header}")?;
        Ok(RecordingWriter { out, extras })
    }

    pub fn write_row(&mut self, row: &RecordingRow) -> std::io::Result<()> {
        let opt = |v: Option<f64>, prec: usize| v.map_or(String::new(), |v| format!("{v:.prec$}"));
        write!(
            self.out,
            "{:.3},{},{},{},{},{:.4}",
            row.t_s,
            opt(row.setpoint_c, 3),
            row.action.map_or(String::new(), |a| a.index().to_string()),
            row.duty_pct,
            u8::from(row.fan),
            row.temp_c
        )?;
        if self.extras.ambient_c {
            write!(self.out, ",{}", opt(row.ambient_c, 4))?;
        }
        if self.extras.true_temp_c {
            write!(self.out, ",{}", opt(row.true_temp_c, 6))?;
        }
        writeln!(self.out)
    }

    /// Flush buffered rows.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// Flush and drop the writer.
    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t_s: f64, action: usize, temp_c: f64) -> RecordingRow {
        let a = Action::from_index(action).unwrap();
        RecordingRow {
            t_s,
            setpoint_c: Some(45.0),
            action: Some(a),
            duty_pct: a.duty_pct(),
            fan: a.is_fan(),
            temp_c,
            ambient_c: Some(24.5),
            true_temp_c: None,
        }
    }

    #[test]
    fn header_is_exactly_canonical() {
        let mut buf = Vec::new();
        let w = RecordingWriter::new(&mut buf, ExtraColumns::default()).unwrap();
        w.finish().unwrap();
        assert_eq!(
            String::from_utf8(buf).unwrap(),
            "t_s,setpoint_c,action,duty_pct,fan,temp_c\n"
        );
    }

    #[test]
    fn round_trips_rows_and_extras() {
        let rec = Recording {
            rows: vec![row(0.0, 10, 25.1234), row(0.5, 3, 26.5), row(1.0, 11, 27.0)],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.csv");
        rec.write_path(&path).unwrap();
        let back = Recording::read_path(&path).unwrap();
        assert_eq!(back, rec);
        assert_eq!(back.period_s(), Some(0.5));
    }

    #[test]
    fn unknown_columns_are_ignored_and_order_does_not_matter() {
        let text = "temp_c,t_s,operator,setpoint_c,action,duty_pct,fan\n30.5,0,alice,40,2,20,0\n";
        let rec = Recording::read(text.as_bytes()).unwrap();
        assert_eq!(rec.rows[0].temp_c, 30.5);
        assert_eq!(rec.rows[0].action.map(Action::index), Some(2));
    }

    #[test]
    fn calibration_rows_may_have_no_action() {
        let text = "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0,,,50,1,30\n";
        let rec = Recording::read(text.as_bytes()).unwrap();
        assert_eq!(rec.rows[0].action, None);
        assert_eq!(rec.rows[0].setpoint_c, None);
        assert!(rec.rows[0].fan);
    }

    #[test]
    fn malformed_files_name_the_line() {
        let cases = [
            (
                "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0,40,1,10,0,30\n0.5,40,12,10,0,30\n",
                3,
                "action",
            ),
            (
                "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0,40,1,10,0,30\n0.5,40,1,10,0,hot\n",
                3,
                "temp_c",
            ),
            (
                "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0,40,1,10,2,30\n",
                2,
                "fan",
            ),
            (
                "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0,40,1,20,0,30\n",
                2,
                "duty 20",
            ),
            (
                "t_s,setpoint_c,action,duty_pct,fan,temp_c\n1,40,1,10,0,30\n0.5,40,1,10,0,30\n",
                3,
                "backwards",
            ),
            (
                "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0,40,1,10,0,30\n0.5,40,1\n",
                3,
                "fields",
            ),
            (
                "t_s,setpoint_c,action,duty_pct,fan,temp_c\n0,40,1,110,0,30\n",
                2,
                "duty_pct",
            ),
        ];
        for (text, line, needle) in cases {
            let err = Recording::read(text.as_bytes()).unwrap_err();
            let msg = err.to_string();
            assert!(msg.starts_with(&format!("line {line}:")), "{msg}");
            assert!(msg.contains(needle), "{msg} lacks {needle}");
        }
    }

    #[test]
    fn missing_columns_and_empty_files_are_errors() {
        let err = Recording::read("t_s,setpoint_c,action,duty_pct,fan\n0,1,1,10,0\n".as_bytes())
            .unwrap_err();
        assert!(matches!(err, RecordingError::MissingColumn("temp_c")));
        let err =
            Recording::read("t_s,setpoint_c,action,duty_pct,fan,temp_c\n".as_bytes()).unwrap_err();
        assert!(matches!(err, RecordingError::Empty));
    }
}

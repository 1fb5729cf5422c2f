//! Push logs: one push per line (JSON Lines), the format of `../shared/docs/push-log.md`. A
//! lab run, a recording or another simulator gives the learner its pushes this way; `slp run`
//! writes one (`pushes.jsonl`) and `slp learn --from` fits the learner to one.
//!
//! Reading is strict: unknown keys, non-finite numbers, non-positive sizes, times that do not
//! increase or samples more than [`MAX_SAMPLE_GAP_S`] apart are refused with the line number and
//! the field. Blank lines are skipped. World frame = the robot base frame, z up, metres,
//! radians, seconds.

use serde::{Deserialize, Serialize};

/// The largest gap between two samples of a path or a force series, s (the format's 20 ms).
pub const MAX_SAMPLE_GAP_S: f64 = 0.020;
/// Slack on the sample gap, s, for times printed with few digits.
const GAP_SLACK_S: f64 = 1e-9;

/// `size`: the box's footprint and height as measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogSize {
    /// Body x extent, m.
    pub length_m: f64,
    /// Body y extent, m.
    pub breadth_m: f64,
    /// Height, m.
    pub height_m: f64,
}

/// `start` and `end`: a box's footprint centre and heading at rest.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogPose {
    /// m.
    pub x_m: f64,
    /// m.
    pub y_m: f64,
    /// Heading of body x, rad.
    pub theta_rad: f64,
}

impl From<LogPose> for slp_hal::PlanarPose {
    fn from(p: LogPose) -> Self {
        Self::new(p.x_m, p.y_m, p.theta_rad)
    }
}

impl From<slp_hal::PlanarPose> for LogPose {
    fn from(p: slp_hal::PlanarPose) -> Self {
        Self {
            x_m: p.x_m,
            y_m: p.y_m,
            theta_rad: p.theta_rad,
        }
    }
}

/// `pusher`: its radius and its centre's path in the table plane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogPusher {
    /// m.
    pub radius_m: f64,
    /// `[t_s, x_m, y_m]`, t from 0, increasing, at most [`MAX_SAMPLE_GAP_S`] apart.
    pub path: Vec<[f64; 3]>,
}

/// The push log format this crate reads and writes: each line's `format_version` (optional on
/// reading, 1 when absent, so logs written to `push-log.md` without it are version 1).
pub const PUSH_LOG_FORMAT_VERSION: u32 = 1;

const fn format_version_default() -> u32 {
    PUSH_LOG_FORMAT_VERSION
}

/// One push: one line of a push log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggedPush {
    /// The format of the line: [`PUSH_LOG_FORMAT_VERSION`] (a line of another version is
    /// refused).
    #[serde(default = "format_version_default")]
    pub format_version: u32,
    /// The box's id: pushes of one id are one box, learned together, in file order.
    #[serde(rename = "box")]
    pub box_id: u64,
    /// As measured.
    pub size: LogSize,
    /// The box at rest before the push.
    pub start: LogPose,
    /// The box at rest after it.
    pub end: LogPose,
    /// The pusher.
    pub pusher: LogPusher,
    /// The measured push force on the box in the table plane, `[t_s, fx_N, fy_N]`, on the
    /// path's clock; absent where the backend cannot measure it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force: Option<Vec<[f64; 3]>>,
    /// Where the push came from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

/// A push log that cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PushLogError {
    /// A line is not a push (bad JSON, a missing or unknown key, a wrong type).
    #[error("line {line}, column {column}: {why}")]
    Syntax {
        /// From 1.
        line: usize,
        /// From 1 (0 when not known).
        column: usize,
        /// serde's message (it names the key).
        why: String,
    },
    /// A push's value is out of its range.
    #[error("line {line}: {field}: {why}")]
    Value {
        /// From 1.
        line: usize,
        /// The key, with its index for a sample (`pusher.path[3]`).
        field: String,
        /// What is wrong.
        why: String,
    },
    /// The log holds no push.
    #[error("the push log holds no push")]
    Empty,
}

/// Parses a whole push log.
///
/// # Errors
/// The first bad line, as [`PushLogError`].
pub fn parse(text: &str) -> Result<Vec<LoggedPush>, PushLogError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let push: LoggedPush = serde_json::from_str(raw).map_err(|e| syntax(line, &e))?;
        check(&push).map_err(|(field, why)| PushLogError::Value { line, field, why })?;
        out.push(push);
    }
    if out.is_empty() {
        return Err(PushLogError::Empty);
    }
    Ok(out)
}

/// The log's text: one line per push, in order.
///
/// # Errors
/// A push whose numbers are not finite (JSON has no NaN), or that [`parse`] would refuse.
pub fn to_jsonl(pushes: &[LoggedPush]) -> Result<String, PushLogError> {
    let mut text = String::new();
    for (i, p) in pushes.iter().enumerate() {
        let line = i + 1;
        check(p).map_err(|(field, why)| PushLogError::Value { line, field, why })?;
        let s = serde_json::to_string(p).map_err(|e| syntax(line, &e))?;
        text.push_str(&s);
        text.push('\n');
    }
    Ok(text)
}

/// serde's error on log line `line`, its own position (always line 1 of the one line) dropped.
fn syntax(line: usize, e: &serde_json::Error) -> PushLogError {
    let text = e.to_string();
    let at = format!(" at line {} column {}", e.line(), e.column());
    PushLogError::Syntax {
        line,
        column: e.column(),
        why: text.strip_suffix(&at).unwrap_or(&text).to_string(),
    }
}

type FieldError = (String, String);

fn finite(field: &str, v: f64) -> Result<(), FieldError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err((field.to_string(), format!("{v} is not a finite number")))
    }
}

fn positive(field: &str, v: f64) -> Result<(), FieldError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err((field.to_string(), format!("{v} must be > 0")))
    }
}

/// A time series `[t, a, b]`: finite, t from 0 up, increasing, gaps at most the format's.
fn series(field: &str, samples: &[[f64; 3]], min_len: usize) -> Result<(), FieldError> {
    if samples.len() < min_len {
        return Err((
            field.to_string(),
            format!("{} sample(s); at least {min_len} are needed", samples.len()),
        ));
    }
    let mut prev: Option<f64> = None;
    for (k, s) in samples.iter().enumerate() {
        let at = format!("{field}[{k}]");
        for v in s {
            finite(&at, *v)?;
        }
        let t = s[0];
        match prev {
            None if t < 0.0 => {
                return Err((at, format!("t = {t} s: times start at 0")));
            }
            Some(p) if t <= p => {
                return Err((at, format!("t = {t} s does not increase (after {p} s)")));
            }
            Some(p) if t - p > MAX_SAMPLE_GAP_S + GAP_SLACK_S => {
                return Err((
                    at,
                    format!(
                        "{:.1} ms after the previous sample; at most {:.0} ms apart",
                        (t - p) * 1e3,
                        MAX_SAMPLE_GAP_S * 1e3
                    ),
                ));
            }
            _ => {}
        }
        prev = Some(t);
    }
    Ok(())
}

fn check(p: &LoggedPush) -> Result<(), FieldError> {
    if p.format_version != PUSH_LOG_FORMAT_VERSION {
        return Err((
            "format_version".into(),
            format!(
                "{}: this slp reads push logs of version {PUSH_LOG_FORMAT_VERSION}",
                p.format_version
            ),
        ));
    }
    positive("size.length_m", p.size.length_m)?;
    positive("size.breadth_m", p.size.breadth_m)?;
    positive("size.height_m", p.size.height_m)?;
    for (name, pose) in [("start", p.start), ("end", p.end)] {
        finite(&format!("{name}.x_m"), pose.x_m)?;
        finite(&format!("{name}.y_m"), pose.y_m)?;
        finite(&format!("{name}.theta_rad"), pose.theta_rad)?;
    }
    positive("pusher.radius_m", p.pusher.radius_m)?;
    series("pusher.path", &p.pusher.path, 2)?;
    if let Some(f) = &p.force {
        series("force", f, 1)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"box": 0, "size": {"length_m": 0.10, "breadth_m": 0.06, "height_m": 0.05}, "start": {"x_m": 0.38, "y_m": -0.15, "theta_rad": 0.30}, "end": {"x_m": 0.41, "y_m": -0.12, "theta_rad": 0.36}, "pusher": {"radius_m": 0.015, "path": [[0.00, 0.3301, -0.1810], [0.01, 0.3310, -0.1801], [0.03, 0.3320, -0.1790]]}, "force": [[0.00, 0.0, 0.0], [0.01, 0.41, 0.38]], "source": "hand-written"}"#;

    fn with(from: &str, to: &str) -> String {
        assert!(GOOD.contains(from), "{from}");
        GOOD.replacen(from, to, 1)
    }

    fn err(text: &str) -> String {
        parse(text).expect_err(text).to_string()
    }

    #[test]
    fn a_good_log_reads_and_writes_back_the_same_pushes() {
        let text = format!("{GOOD}\n\n{}\n", with(r#""box": 0"#, r#""box": 7"#));
        let pushes = parse(&text).unwrap();
        assert_eq!(pushes.len(), 2);
        assert_eq!(pushes[1].box_id, 7);
        assert_eq!(pushes[0].pusher.path.len(), 3);
        assert_eq!(pushes[0].force.as_ref().map(Vec::len), Some(2));
        assert_eq!(parse(&to_jsonl(&pushes).unwrap()).unwrap(), pushes);
    }

    #[test]
    fn optional_keys_may_be_absent() {
        let text = with(
            r#", "force": [[0.00, 0.0, 0.0], [0.01, 0.41, 0.38]], "source": "hand-written""#,
            "",
        );
        let p = parse(&text).unwrap();
        assert_eq!((p[0].force.clone(), p[0].source.clone()), (None, None));
        // Written back without them.
        assert!(!to_jsonl(&p).unwrap().contains("force"));
    }

    /// A line without `format_version` (as `push-log.md` writes them) is version 1, and every
    /// line written says so; another version is refused with its line.
    #[test]
    fn a_line_is_format_version_1_and_another_version_is_refused() {
        let p = parse(GOOD).unwrap();
        assert_eq!(p[0].format_version, 1);
        assert!(
            to_jsonl(&p)
                .unwrap()
                .starts_with(r#"{"format_version":1,"box":0,"#)
        );
        let v1 = with(r#"{"box": 0"#, r#"{"format_version": 1, "box": 0"#);
        assert_eq!(parse(&v1).unwrap(), p);
        let v2 = with(r#"{"box": 0"#, r#"{"format_version": 2, "box": 0"#);
        assert_eq!(
            err(&format!("{GOOD}\n{v2}")),
            "line 2: format_version: 2: this slp reads push logs of version 1"
        );
        let bad = with(r#"{"box": 0"#, r#"{"format_version": "one", "box": 0"#);
        assert!(err(&bad).contains("line 1"), "{}", err(&bad));
    }

    #[test]
    fn garbage_is_refused_with_its_line_and_field() {
        let cases = [
            (
                format!("{GOOD}\nnot json"),
                "line 2, column |expected ident",
            ),
            (
                with(r#""source""#, r#""colour""#),
                "line 1, column |unknown field `colour`",
            ),
            (
                with(r#""box": 0, "#, ""),
                "line 1, column |missing field `box`",
            ),
            (
                with(r#""box": 0"#, r#""box": -1"#),
                "line 1, column |invalid value: integer `-1`",
            ),
            (
                with("0.10", "-0.10"),
                "line 1: size.length_m: -0.1 must be > 0",
            ),
            (with("0.015", "0"), "line 1: pusher.radius_m: 0 must be > 0"),
            (
                with(r#""x_m": 0.38"#, r#""x_m": 1e999"#),
                "line 1, column |number out of range",
            ),
            (
                with("[0.01, 0.3310, -0.1801]", "[0.00, 0.3310, -0.1801]"),
                "line 1: pusher.path[1]: t = 0 s does not increase (after 0 s)",
            ),
            (
                with("[0.03, 0.3320", "[0.06, 0.3320"),
                "line 1: pusher.path[2]: 50.0 ms after the previous sample; at most 20 ms apart",
            ),
            (
                with("[[0.00, 0.3301, -0.1810], [0.01, 0.3310, -0.1801], ", "["),
                "line 1: pusher.path: 1 sample(s); at least 2 are needed",
            ),
            (
                with("[0.00, 0.3301", "[-0.01, 0.3301"),
                "line 1: pusher.path[0]: t = -0.01 s: times start at 0",
            ),
            (with("[0.01, 0.41, 0.38]", "[0.005, 0.41, 0.38]"), ""),
            (
                with(r#""length_m": 0.10, "#, ""),
                "line 1, column |missing field `length_m`",
            ),
            (
                with(r#""x_m": 0.38"#, r#""x_m": NaN"#),
                "line 1, column |expected value",
            ),
            (String::from("\n \n"), "the push log holds no push"),
        ];
        for (text, want) in cases {
            if want.is_empty() {
                // A force series on its own times is fine.
                assert!(parse(&text).is_ok(), "{text}");
                continue;
            }
            let got = err(&text);
            // "prefix|part": serde's column is where its parser stood, not asserted.
            let (prefix, part) = want.split_once('|').unwrap_or((want, ""));
            assert!(
                got.starts_with(prefix) && got.contains(part),
                "{got:?} should start with {prefix:?} and hold {part:?}"
            );
        }
    }

    #[test]
    fn nan_cannot_be_written_into_a_log() {
        let mut p = parse(GOOD).unwrap();
        p[0].end.theta_rad = f64::NAN;
        let e = to_jsonl(&p).unwrap_err().to_string();
        assert_eq!(e, "line 1: end.theta_rad: NaN is not a finite number");
    }
}

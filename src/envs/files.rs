//! The files `opac rollout` reads: a physics state (`{"qpos": [...], "qvel": [...]}`)
//! and a sequence of actions (one a row, comma-separated, no header). Both are parsed
//! from text here, so that they can be checked without a simulation or a file system;
//! the command line reads the files and names them in its messages.

use super::api::{EnvSpec, PhysState};
use serde::Deserialize;

/// Why a state or an actions text was refused. Each message says what is wrong with the
/// file, written for the caller to put the file's name before it
/// (`actions.csv row 2 is empty`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvFileError {
    /// The state is not a JSON object of exactly `qpos` and `qvel`, arrays of numbers.
    #[error("is not a state: expected {{\"qpos\": [numbers], \"qvel\": [numbers]}}: {message}")]
    NotAState {
        /// The JSON parser's complaint, with its line and column.
        message: String,
    },
    /// An actions row holds nothing (or only blanks).
    #[error("row {row} is empty")]
    EmptyRow {
        /// The row, counting from 1.
        row: usize,
    },
    /// An actions entry that does not parse as a number.
    #[error("row {row} column {column}: '{field}' is not a number")]
    NotANumber {
        /// The row, counting from 1.
        row: usize,
        /// The column, counting from 1.
        column: usize,
        /// The entry, trimmed.
        field: String,
    },
    /// An actions entry that parses to NaN or an infinity (`1e400` included).
    #[error("row {row} column {column}: {value} is not finite")]
    NotFinite {
        /// The row, counting from 1.
        row: usize,
        /// The column, counting from 1.
        column: usize,
        /// The parsed value.
        value: f64,
    },
    /// An actions row with another number of entries than the task's action.
    #[error("row {row} has {got} entries, {task} takes {want}")]
    RowLength {
        /// The row, counting from 1.
        row: usize,
        /// Its entries.
        got: usize,
        /// The task.
        task: String,
        /// The task's [`EnvSpec::act_dim`].
        want: usize,
    },
    /// The actions text has no row.
    #[error("holds no actions")]
    NoActions,
}

/// The state file; unknown keys are refused so that a typo does not pass silently.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StateFile {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
}

/// Parses a state file's text. Its lengths are the task's to check
/// ([`super::Env::set_state`]); JSON holds no NaN or infinity, so every entry is finite.
pub fn parse_state(text: &str) -> Result<PhysState, EnvFileError> {
    let state: StateFile = serde_json::from_str(text).map_err(|e| EnvFileError::NotAState {
        message: e.to_string(),
    })?;
    Ok(PhysState {
        qpos: state.qpos,
        qvel: state.qvel,
    })
}

/// Parses an actions file's text and checks every row against `spec` (its length, and
/// every entry finite), so that a bad row is refused before anything is stepped. The
/// first fault in reading order is the one reported.
pub fn parse_actions(text: &str, spec: &EnvSpec) -> Result<Vec<Vec<f64>>, EnvFileError> {
    let mut actions = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let row = i + 1;
        if line.trim().is_empty() {
            return Err(EnvFileError::EmptyRow { row });
        }
        let mut action = Vec::with_capacity(spec.act_dim);
        for (j, field) in line.split(',').enumerate() {
            let column = j + 1;
            let field = field.trim();
            let value: f64 = field.parse().map_err(|_| EnvFileError::NotANumber {
                row,
                column,
                field: field.to_string(),
            })?;
            if !value.is_finite() {
                return Err(EnvFileError::NotFinite { row, column, value });
            }
            action.push(value);
        }
        if action.len() != spec.act_dim {
            return Err(EnvFileError::RowLength {
                row,
                got: action.len(),
                task: spec.name.clone(),
                want: spec.act_dim,
            });
        }
        actions.push(action);
    }
    if actions.is_empty() {
        return Err(EnvFileError::NoActions);
    }
    Ok(actions)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(act_dim: usize) -> EnvSpec {
        EnvSpec {
            name: "Test-v0".into(),
            obs_dim: 1,
            act_dim,
            act_low: vec![-1.0; act_dim],
            act_high: vec![1.0; act_dim],
            max_episode_steps: 10,
        }
    }

    #[test]
    fn states_parse_and_faults_are_named() {
        let s = parse_state(r#"{"qpos": [1, -2.5], "qvel": []}"#).unwrap();
        assert_eq!((s.qpos, s.qvel), (vec![1.0, -2.5], vec![]));
        for bad in [
            "",
            r#"{"qpos": [0]}"#,
            r#"{"qpos": [0], "qvel": [0], "qacc": [0]}"#,
            r#"{"qpos": [NaN], "qvel": [0]}"#,
            r#"{"qpos": [1e400], "qvel": [0]}"#,
        ] {
            let e = parse_state(bad).unwrap_err();
            assert!(matches!(e, EnvFileError::NotAState { .. }), "{bad}: {e}");
            assert!(e.to_string().starts_with("is not a state: expected"), "{e}");
        }
    }

    #[test]
    fn actions_parse_and_the_first_fault_is_named() {
        let a = parse_actions("0.5, -1\r\n0,1e-3\n", &spec(2)).unwrap();
        assert_eq!(a, vec![vec![0.5, -1.0], vec![0.0, 0.001]]);
        for (text, message) in [
            ("", "holds no actions"),
            ("0,0\n \n0,0\n", "row 2 is empty"),
            ("0,x,0\n", "row 1 column 2: 'x' is not a number"),
            ("0,inf\n", "row 1 column 2: inf is not finite"),
            ("0,1e400\n", "row 1 column 2: inf is not finite"),
            ("0,0\n0\n", "row 2 has 1 entries, Test-v0 takes 2"),
        ] {
            let e = parse_actions(text, &spec(2)).unwrap_err();
            assert_eq!(e.to_string(), message, "{text:?}");
        }
    }
}

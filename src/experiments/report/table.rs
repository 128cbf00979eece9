//! The report's one CSV writer.

use super::ReportError;
use std::path::Path;

/// Writes `header` and `rows` to `path` as CSV, quoting a field only where it needs it.
pub fn write_csv<R, S>(path: &Path, header: &[&str], rows: R) -> Result<(), ReportError>
where
    R: IntoIterator<Item = Vec<S>>,
    S: AsRef<[u8]>,
{
    let io = |e: csv::Error| ReportError::Io {
        path: path.to_path_buf(),
        source: e.into(),
    };
    let mut w = csv::Writer::from_path(path).map_err(io)?;
    w.write_record(header).map_err(io)?;
    for row in rows {
        w.write_record(row).map_err(io)?;
    }
    w.flush().map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

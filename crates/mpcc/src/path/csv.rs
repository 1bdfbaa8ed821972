//! `x,y` rows (m) to points.

use super::PathError;
use nalgebra::Vector2;

/// Parses the rows; see [`Path::from_csv`](super::Path::from_csv) for the format.
pub(super) fn parse(text: &str) -> Result<Vec<Vector2<f64>>, PathError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut points = Vec::new();
    let mut seen_row = false;
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let row = raw.split('#').next().unwrap_or("").trim();
        if row.is_empty() {
            continue;
        }
        let fields: Vec<&str> = if row.contains(',') {
            row.split(',').map(str::trim).collect()
        } else if row.contains(';') {
            row.split(';').map(str::trim).collect()
        } else {
            row.split_whitespace().collect()
        };
        let first_row = !seen_row;
        seen_row = true;
        if first_row && fields.iter().all(|f| f.parse::<f64>().is_err()) {
            continue; // header such as "x,y" or "x_m,y_m"
        }
        if fields.len() != 2 {
            return Err(PathError::Csv {
                line,
                message: format!(
                    "expected 2 fields 'x,y' (m), found {} in '{}'",
                    fields.len(),
                    cli_support::excerpt(row)
                ),
            });
        }
        let number = |field: &str, name: &str| -> Result<f64, PathError> {
            match field.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(_) => Err(PathError::Csv {
                    line,
                    message: format!(
                        "{name} = '{}' is not a finite number",
                        cli_support::excerpt(field)
                    ),
                }),
                Err(_) => Err(PathError::Csv {
                    line,
                    message: format!(
                        "{name} = '{}' is not a number (expected e.g. 0.125)",
                        cli_support::excerpt(field)
                    ),
                }),
            }
        };
        points.push(Vector2::new(
            number(fields[0], "x")?,
            number(fields[1], "y")?,
        ));
    }
    Ok(points)
}

//! Polygon files: a closed polygon as CSV text, read as untrusted data.
//!
//! The rules, which are the interface (every line that breaks one is an error naming its
//! line; no line is ever skipped silently):
//!
//! - the file is read by [`read_text`]: a regular file of at most
//!   [`MAX_POLYGON_BYTES`](crate::model::input_file::MAX_POLYGON_BYTES), UTF-8 (a byte
//!   order mark is dropped) or UTF-16 with a byte order mark; `\n` or `\r\n` line ends;
//! - one point `x,y` per record; the delimiter is `,`, unless the first line that is
//!   neither blank nor a comment has no `,` but a `;` or a tab, which is then the
//!   delimiter of the whole file;
//! - fields are trimmed of white space and may be quoted (`"1.5","2"`);
//! - blank lines and lines whose first non-blank character is `#` are ignored;
//! - the first line that is neither blank nor a comment may be the header: exactly the
//!   two column names `x` and `y` (case-insensitive, trimmed); nothing else is a header,
//!   and any other line that is not two numbers, anywhere, is an error;
//! - a record with other than two fields is an error naming its field count;
//! - both numbers must be finite: `nan`, `inf` and `1e999` are errors naming the column;
//! - at least one point, and at most [`MAX_NODES_PER_CURVE`].
//!
//! Line numbers are the 1-based lines a text editor shows (comments and blank lines
//! counted); for a quoted field that spans lines, the last line of its record.
//!
//! Whether the points make a valid curve (at least 3, counterclockwise, simple) is
//! checked later by [`crate::model::curve`]; this module only reads them.

use std::path::Path;

use thiserror::Error;

use crate::model::error::{Error, Result};
use crate::model::input_file::{POLYGON_FILE, read_text};

/// The most nodes one curve may have: the sweep's limit on `nodes` (2^20), which also
/// bounds a polygon file (and sets [`MAX_POLYGON_BYTES`](crate::model::input_file::MAX_POLYGON_BYTES)).
pub const MAX_NODES_PER_CURVE: usize = 1 << 20;

/// The most characters of a line that a message quotes.
const SHOWN_CHARS: usize = 60;

/// What is wrong with the text of a polygon file.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum PolygonProblem {
    #[error("line {line}: `{text}` is not two numbers x,y{hint}")]
    NotNumbers {
        line: u64,
        text: String,
        hint: &'static str,
    },
    #[error("line {line}: {fields} fields in `{text}`, expected 2 (x,y)")]
    FieldCount {
        line: u64,
        fields: usize,
        text: String,
    },
    #[error("line {line}, column {column}: `{text}` is not a finite number")]
    NonFinite {
        line: u64,
        column: &'static str,
        text: String,
    },
    #[error("{points} points, over the limit of {limit} nodes per curve")]
    TooMany { points: usize, limit: usize },
    #[error("no points (a polygon file needs one `x,y` line per node)")]
    NoPoints,
    #[error("line {line}: {message}")]
    Csv { line: u64, message: String },
}

/// Reads a polygon from a CSV file by the rules of the module doc. Errors name the file,
/// and the line where there is one.
pub fn read_polygon_csv(path: &Path) -> Result<Vec<[f64; 2]>> {
    let text = read_text(path, POLYGON_FILE)?;
    parse_polygon_csv(&text).map_err(|problem| Error::PolygonFile {
        path: path.display().to_string(),
        problem,
    })
}

/// Parses the text of a polygon file (see the module doc).
pub fn parse_polygon_csv(text: &str) -> std::result::Result<Vec<[f64; 2]>, PolygonProblem> {
    parse_with_limit(text, MAX_NODES_PER_CURVE)
}

fn parse_with_limit(
    text: &str,
    max_points: usize,
) -> std::result::Result<Vec<[f64; 2]>, PolygonProblem> {
    let delimiter = delimiter_of(text);
    let mut reader = csv::ReaderBuilder::new()
        .delimiter(delimiter)
        .has_headers(false)
        .flexible(true)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let bytes = text.as_bytes();
    let mut record = csv::StringRecord::new();
    let mut points = Vec::new();
    let mut total = 0usize;
    let mut first = true;
    loop {
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                let line = e.position().map_or(0, csv::Position::line);
                return Err(PolygonProblem::Csv {
                    line,
                    message: e.to_string(),
                });
            }
        }
        // csv puts a record's own position where the previous record ended (before the
        // blank and comment lines it skipped), so take the line from where this record
        // ends instead: csv counts every `\n` it has read, the record's own included.
        let end = reader.position();
        let ended_by_newline = usize::try_from(end.byte())
            .ok()
            .and_then(|b| b.checked_sub(1))
            .and_then(|b| bytes.get(b))
            == Some(&b'\n');
        let line = end.line() - u64::from(ended_by_newline);
        let x = record.get(0).unwrap_or("").trim();
        // A line of spaces only is a blank line; a comment may be indented.
        if (record.len() == 1 && x.is_empty()) || x.starts_with('#') {
            continue;
        }
        let was_first = std::mem::replace(&mut first, false);
        let fields = record.len();
        if was_first && fields == 2 && is_header(&record) {
            continue;
        }
        let numbers: Vec<Option<f64>> = record.iter().map(|f| f.trim().parse().ok()).collect();
        let shown = || shown(text, &record, delimiter, line);
        if numbers.iter().any(Option::is_none) {
            return Err(PolygonProblem::NotNumbers {
                line,
                text: shown(),
                hint: if was_first {
                    " (the only header allowed is `x,y`, on the first line)"
                } else {
                    ""
                },
            });
        }
        if fields != 2 {
            return Err(PolygonProblem::FieldCount {
                line,
                fields,
                text: shown(),
            });
        }
        let mut point = [0.0; 2];
        for (c, column) in ["x", "y"].into_iter().enumerate() {
            let value = numbers[c].unwrap_or(f64::NAN);
            if !value.is_finite() {
                return Err(PolygonProblem::NonFinite {
                    line,
                    column,
                    text: record.get(c).unwrap_or("").trim().to_string(),
                });
            }
            point[c] = value;
        }
        total += 1;
        // Past the limit, count the rest (for the message) without keeping it.
        if total <= max_points {
            points.push(point);
        }
    }
    if total > max_points {
        return Err(PolygonProblem::TooMany {
            points: total,
            limit: max_points,
        });
    }
    if points.is_empty() {
        return Err(PolygonProblem::NoPoints);
    }
    Ok(points)
}

/// `,`, or `;` or a tab when the first line that is neither blank nor a comment has no
/// `,` but one of these (the first of them on that line).
fn delimiter_of(text: &str) -> u8 {
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'));
    match first {
        Some(l) if !l.contains(',') => l.bytes().find(|&b| b == b';' || b == b'\t').unwrap_or(b','),
        _ => b',',
    }
}

fn is_header(record: &csv::StringRecord) -> bool {
    let name = |i: usize| record.get(i).unwrap_or("").trim().to_ascii_lowercase();
    name(0) == "x" && name(1) == "y"
}

/// The record's line as the file has it (its last line, for a record over several lines),
/// shortened to [`SHOWN_CHARS`] characters and with control characters escaped.
fn shown(text: &str, record: &csv::StringRecord, delimiter: u8, line: u64) -> String {
    let raw = usize::try_from(line)
        .ok()
        .and_then(|n| n.checked_sub(1))
        .and_then(|n| text.split('\n').nth(n))
        .map(|l| l.trim_end_matches('\r').trim().to_string())
        .unwrap_or_else(|| {
            let d = char::from(delimiter).to_string();
            record.iter().collect::<Vec<_>>().join(&d)
        });
    let mut out: String = raw
        .chars()
        .take(SHOWN_CHARS)
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect();
    if raw.chars().count() > SHOWN_CHARS {
        out.push('…');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(text: &str) -> Vec<[f64; 2]> {
        match parse_polygon_csv(text) {
            Ok(p) => p,
            Err(e) => panic!("{text:?}: {e}"),
        }
    }

    fn problem(text: &str) -> PolygonProblem {
        match parse_polygon_csv(text) {
            Ok(p) => panic!("{text:?} parsed to {p:?}"),
            Err(e) => e,
        }
    }

    const SQUARE: [[f64; 2]; 3] = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.5]];

    #[test]
    fn header_comments_and_blank_lines() {
        assert_eq!(points("x,y\n0,0\n1,0\n\n# c\n0,1.5\n"), SQUARE);
        assert_eq!(points("0,0\n1,0\n0,1.5"), SQUARE); // no header, no final newline
        assert_eq!(
            points(" X , Y \n0,0\n  # indented\n   \n1,0\n0,1.5\n"),
            SQUARE
        );
        assert_eq!(points("# made by hand\n\nx,y\n0,0\n1,0\n0,1.5\n"), SQUARE);
    }

    #[test]
    fn crlf_and_bom_file_parses() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.csv");
        std::fs::write(&path, b"\xEF\xBB\xBFx,y\r\n0,0\r\n1,0\r\n\r\n0,1.5\r\n").unwrap();
        assert_eq!(read_polygon_csv(&path).unwrap(), SQUARE);
    }

    #[test]
    fn utf16_files_with_bom_parse() {
        let dir = tempfile::tempdir().unwrap();
        let text = "x,y\r\n0,0\r\n1,0\r\n0,1.5\r\n";
        for (name, bom, unit) in [
            (
                "le.csv",
                [0xFF, 0xFE],
                u16::to_le_bytes as fn(u16) -> [u8; 2],
            ),
            ("be.csv", [0xFE, 0xFF], u16::to_be_bytes),
        ] {
            let mut bytes = bom.to_vec();
            bytes.extend(text.encode_utf16().flat_map(unit));
            let path = dir.path().join(name);
            std::fs::write(&path, bytes).unwrap();
            assert_eq!(read_polygon_csv(&path).unwrap(), SQUARE, "{name}");
        }
    }

    #[test]
    fn semicolon_tab_and_quoted_fields() {
        assert_eq!(points("x;y\n0;0\n1 ; 0\n0;1.5\n"), SQUARE);
        assert_eq!(points("0\t0\n1\t0\n0\t1.5\n"), SQUARE);
        assert_eq!(
            points("\"x\",\"y\"\n\"0\",\"0\"\n\" 1 \",0\n0,\"1.5\"\n"),
            SQUARE
        );
        // The delimiter is the first data line's: a `;` file with a `,` later fails there.
        assert_eq!(
            problem("0;0\n1,0;0\n"),
            PolygonProblem::NotNumbers {
                line: 2,
                text: "1,0;0".into(),
                hint: ""
            }
        );
    }

    #[test]
    fn leading_text_line_other_than_x_y_is_an_error() {
        for header in ["a,b", "x,y,z", "px,py", "x", "Polygon"] {
            let e = problem(&format!("{header}\n0,0\n1,0\n0,1\n"));
            assert!(
                matches!(&e, PolygonProblem::NotNumbers { line: 1, text, .. } if text == header),
                "{header}: {e:?}"
            );
            assert!(
                e.to_string().starts_with(&format!("line 1: `{header}`")),
                "{e}"
            );
        }
        // Only the first line may be the header.
        let e = problem("0,0\nx,y\n1,0\n");
        assert_eq!(e.to_string(), "line 2: `x,y` is not two numbers x,y");
        let e = problem("x,y\nx,y\n1,0\n");
        assert!(
            matches!(e, PolygonProblem::NotNumbers { line: 2, .. }),
            "{e:?}"
        );
    }

    #[test]
    fn text_line_in_the_middle_names_its_line() {
        let e = problem("0,0\n1,zero\n");
        assert_eq!(e.to_string(), "line 2: `1,zero` is not two numbers x,y");
        // Comments and blank lines count, CRLF or not.
        for nl in ["\n", "\r\n"] {
            let text = [
                "x,y", "# c", "0,0", "", "  ", "1,0", "# d", "", "oops", "0,1",
            ]
            .join(nl);
            let e = problem(&text);
            assert_eq!(
                e,
                PolygonProblem::NotNumbers {
                    line: 9,
                    text: "oops".into(),
                    hint: ""
                },
                "{text:?}"
            );
        }
        // The last line, without a newline.
        assert!(matches!(
            problem("0,0\n\n1,0\n2,b"),
            PolygonProblem::NotNumbers { line: 4, .. }
        ));
    }

    #[test]
    fn long_lines_are_shortened() {
        let long = "a".repeat(200);
        let PolygonProblem::NotNumbers { text, .. } = problem(&format!("0,0\n{long},1\n")) else {
            panic!("not NotNumbers")
        };
        assert_eq!(text.chars().count(), SHOWN_CHARS + 1);
        assert!(text.ends_with('…'));
    }

    #[test]
    fn field_count() {
        let e = problem("0,0,3\n");
        assert_eq!(
            e.to_string(),
            "line 1: 3 fields in `0,0,3`, expected 2 (x,y)"
        );
        assert_eq!(
            problem("0,0\n# c\n5\n"),
            PolygonProblem::FieldCount {
                line: 3,
                fields: 1,
                text: "5".into()
            }
        );
        assert_eq!(
            problem("0,0\n1,0,\n"),
            PolygonProblem::NotNumbers {
                line: 2,
                text: "1,0,".into(),
                hint: ""
            }
        );
    }

    #[test]
    fn non_finite_numbers_name_line_and_column() {
        for (text, line, column, value) in [
            ("0,0\nnan,1\n", 2, "x", "nan"),
            ("0,0\n1, inf\n", 2, "y", "inf"),
            ("x,y\n0,0\n\n1e999,0\n", 4, "x", "1e999"),
            ("0,-infinity\n", 1, "y", "-infinity"),
        ] {
            assert_eq!(
                problem(text),
                PolygonProblem::NonFinite {
                    line,
                    column,
                    text: value.into()
                },
                "{text:?}"
            );
        }
        assert_eq!(
            problem("0,0\n1e999,0\n").to_string(),
            "line 2, column x: `1e999` is not a finite number"
        );
    }

    #[test]
    fn empty_files_have_no_points() {
        for text in ["", "\n\n", " \r\n", "x,y\n", "# only a comment\n"] {
            assert_eq!(problem(text), PolygonProblem::NoPoints, "{text:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.csv");
        std::fs::write(&path, "").unwrap();
        let e = read_polygon_csv(&path).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: no points (a polygon file needs one `x,y` line per node)",
                path.display()
            )
        );
    }

    #[test]
    fn too_many_points() {
        let text = "0,0\n1,0\n0,1\n1,1\n";
        assert_eq!(parse_with_limit(text, 4).unwrap().len(), 4);
        assert_eq!(
            parse_with_limit(text, 3),
            Err(PolygonProblem::TooMany {
                points: 4,
                limit: 3
            })
        );
        assert_eq!(
            PolygonProblem::TooMany {
                points: MAX_NODES_PER_CURVE + 1,
                limit: MAX_NODES_PER_CURVE
            }
            .to_string(),
            "1048577 points, over the limit of 1048576 nodes per curve"
        );
    }

    /// What the file reader rejects reaches the caller of `read_polygon_csv` by path.
    #[cfg(unix)]
    #[test]
    fn devices_are_rejected() {
        let zero = Path::new("/dev/zero");
        if !zero.exists() {
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("zero.csv");
        std::os::unix::fs::symlink(zero, &link).unwrap();
        let e = read_polygon_csv(&link).unwrap_err().to_string();
        assert!(
            e.contains("is a character device, not a regular file"),
            "{e}"
        );
        assert!(e.starts_with(&link.display().to_string()), "{e}");
    }
}

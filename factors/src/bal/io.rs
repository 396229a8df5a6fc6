//! Reading and writing BAL text files (plain or `.bz2`).
//!
//! The reader tokenises the raw bytes (no per-line `String`s) and parses numbers with the
//! standard library's correctly rounded float parser; every error names the file and the line.

use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{BalObservation, BalProblem};

/// What a token of a BAL file stands for (used in error messages).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BalItem {
    /// The header's camera count.
    NumCameras,
    /// The header's point count.
    NumPoints,
    /// The header's observation count.
    NumObservations,
    /// The camera index of observation `.0`.
    ObservationCamera(usize),
    /// The point index of observation `.0`.
    ObservationPoint(usize),
    /// Pixel coordinate `.1` (0 = x, 1 = y) of observation `.0`.
    ObservationPixel(usize, usize),
    /// Parameter `.1` of camera `.0`.
    CameraParameter(usize, usize),
    /// Coordinate `.1` of point `.0`.
    PointCoordinate(usize, usize),
}

impl fmt::Display for BalItem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NumCameras => write!(f, "the number of cameras"),
            Self::NumPoints => write!(f, "the number of points"),
            Self::NumObservations => write!(f, "the number of observations"),
            Self::ObservationCamera(i) => write!(f, "the camera index of observation {i}"),
            Self::ObservationPoint(i) => write!(f, "the point index of observation {i}"),
            Self::ObservationPixel(i, c) => {
                write!(f, "pixel {} of observation {i}", ["x", "y"][c.min(1)])
            }
            Self::CameraParameter(i, k) => write!(f, "parameter {k} of camera {i}"),
            Self::PointCoordinate(i, k) => write!(f, "coordinate {k} of point {i}"),
        }
    }
}

/// Why a BAL file could not be read or written. Every variant names the file; parse errors
/// also name the (1-based) line.
#[derive(Debug, Error)]
pub enum BalError {
    /// Opening, reading, decompressing or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file ended before `item` (the header's counts announce more data).
    #[error("{path}:{line}: file truncated: expected {item}, found end of file")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Last line of the file.
        line: usize,
        /// What was expected next.
        item: BalItem,
    },
    /// A token is not a number of the expected kind.
    #[error("{path}:{line}: expected {item} ({kind}), found {token:?}")]
    InvalidNumber {
        /// The file.
        path: PathBuf,
        /// Line of the token.
        line: usize,
        /// What the token stands for.
        item: BalItem,
        /// `"a non-negative integer"` or `"a real number"`.
        kind: &'static str,
        /// The token (lossy UTF-8, at most 40 bytes).
        token: String,
    },
    /// A real number is infinite or NaN.
    #[error("{path}:{line}: {item} is not finite ({value})")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// Line of the value.
        line: usize,
        /// What the value stands for.
        item: BalItem,
        /// The value.
        value: f64,
    },
    /// An observation refers to a camera or point that does not exist.
    #[error("{path}:{line}: {item} is {index}, but the header declares {count}")]
    IndexOutOfRange {
        /// The file.
        path: PathBuf,
        /// Line of the index.
        line: usize,
        /// Which index.
        item: BalItem,
        /// The index read.
        index: usize,
        /// Number of cameras or points declared.
        count: usize,
    },
    /// The header's counts are inconsistent (observations without cameras or points).
    #[error("{path}:1: inconsistent header: {message}")]
    InvalidHeader {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Data follows the last point: the header's counts are smaller than the file's contents.
    #[error("{path}:{line}: unexpected data {token:?} after the last point (the header's counts do not match the file)")]
    TrailingData {
        /// The file.
        path: PathBuf,
        /// Line of the first extra token.
        line: usize,
        /// The first extra token (lossy UTF-8, at most 40 bytes).
        token: String,
    },
    /// The problem to write is inconsistent (lengths differ from the counts, indices out of
    /// range).
    #[error("{path}: cannot write an inconsistent BAL problem: {reason}")]
    InconsistentProblem {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: super::BalInconsistency,
    },
}

/// Whether `path` names a bzip2-compressed file (extension `.bz2`).
fn is_bz2(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("bz2"))
}

/// Reads a BAL problem from `path`: plain text, or bzip2-compressed when the name ends in
/// `.bz2`.
///
/// The format (0-based indices):
///
/// ```text
/// num_cameras num_points num_observations
/// camera_index point_index x y          (num_observations lines)
/// 9 camera parameters per camera        (ω, t, f, k1, k2; any whitespace layout)
/// 3 coordinates per point
/// ```
///
/// Errors name the file and line: truncated file, non-numbers, non-finite values, indices out of
/// range, data after the last point. Never panics.
pub fn read_bal(path: impl AsRef<Path>) -> Result<BalProblem, BalError> {
    let path = path.as_ref();
    let io = |source| BalError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    if is_bz2(path) {
        bzip2::read::MultiBzDecoder::new(file)
            .read_to_end(&mut bytes)
            .map_err(io)?;
    } else {
        file.read_to_end(&mut bytes).map_err(io)?;
    }
    parse_bal(&bytes, path)
}

/// Parses the text of a BAL file held in memory; `path` is only used in error messages.
pub fn parse_bal(bytes: &[u8], path: &Path) -> Result<BalProblem, BalError> {
    let mut t = Tokenizer {
        bytes,
        pos: 0,
        line: 1,
        path,
    };
    let num_cameras = t.integer(BalItem::NumCameras)?;
    let num_points = t.integer(BalItem::NumPoints)?;
    let num_observations = t.integer(BalItem::NumObservations)?;
    if num_observations > 0 && (num_cameras == 0 || num_points == 0) {
        return Err(BalError::InvalidHeader {
            path: path.to_path_buf(),
            message: format!(
                "{num_observations} observations of {num_cameras} cameras and {num_points} points"
            ),
        });
    }
    // Never trust the header for allocation: each number takes at least two bytes.
    let cap = |count: usize, per: usize| count.min(bytes.len() / (2 * per) + 1);

    let mut observations = Vec::with_capacity(cap(num_observations, 4));
    for i in 0..num_observations {
        let camera = t.index(BalItem::ObservationCamera(i), num_cameras)?;
        let point = t.index(BalItem::ObservationPoint(i), num_points)?;
        let x = t.real(BalItem::ObservationPixel(i, 0))?;
        let y = t.real(BalItem::ObservationPixel(i, 1))?;
        observations.push(BalObservation {
            camera,
            point,
            xy: [x, y],
        });
    }
    let mut cameras = Vec::with_capacity(cap(num_cameras, 9));
    for i in 0..num_cameras {
        let mut c = [0.0; 9];
        for (k, v) in c.iter_mut().enumerate() {
            *v = t.real(BalItem::CameraParameter(i, k))?;
        }
        cameras.push(c);
    }
    let mut points = Vec::with_capacity(cap(num_points, 3));
    for i in 0..num_points {
        let mut p = [0.0; 3];
        for (k, v) in p.iter_mut().enumerate() {
            *v = t.real(BalItem::PointCoordinate(i, k))?;
        }
        points.push(p);
    }
    if let Some((token, line)) = t.next_token() {
        return Err(BalError::TrailingData {
            path: path.to_path_buf(),
            line,
            token: show(token),
        });
    }
    Ok(BalProblem {
        num_cameras,
        num_points,
        observations,
        cameras,
        points,
    })
}

/// A token for an error message: lossy UTF-8, at most 40 bytes.
fn show(token: &[u8]) -> String {
    String::from_utf8_lossy(&token[..token.len().min(40)]).into_owned()
}

/// Whitespace-separated tokens of a byte buffer, with line tracking.
struct Tokenizer<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
    path: &'a Path,
}

impl<'a> Tokenizer<'a> {
    /// The next token and its line, or `None` at the end.
    #[inline]
    fn next_token(&mut self) -> Option<(&'a [u8], usize)> {
        let bytes = self.bytes;
        let mut pos = self.pos;
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            if bytes[pos] == b'\n' {
                self.line += 1;
            }
            pos += 1;
        }
        if pos == bytes.len() {
            self.pos = pos;
            return None;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        self.pos = pos;
        Some((&bytes[start..pos], self.line))
    }

    #[inline]
    fn expect(&mut self, item: BalItem) -> Result<(&'a [u8], usize), BalError> {
        self.next_token().ok_or_else(|| BalError::Truncated {
            path: self.path.to_path_buf(),
            line: self.line,
            item,
        })
    }

    fn invalid(&self, line: usize, item: BalItem, kind: &'static str, token: &[u8]) -> BalError {
        BalError::InvalidNumber {
            path: self.path.to_path_buf(),
            line,
            item,
            kind,
            token: show(token),
        }
    }

    /// A non-negative decimal integer (digits only).
    #[inline]
    fn integer_at(&mut self, item: BalItem) -> Result<(usize, usize), BalError> {
        const KIND: &str = "a non-negative integer";
        let (token, line) = self.expect(item)?;
        let mut value: usize = 0;
        for &b in token {
            let digit = b.wrapping_sub(b'0');
            if digit > 9 {
                return Err(self.invalid(line, item, KIND, token));
            }
            value = value
                .checked_mul(10)
                .and_then(|v| v.checked_add(usize::from(digit)))
                .ok_or_else(|| self.invalid(line, item, KIND, token))?;
        }
        Ok((value, line))
    }

    fn integer(&mut self, item: BalItem) -> Result<usize, BalError> {
        self.integer_at(item).map(|(v, _)| v)
    }

    /// An index below `count`.
    #[inline]
    fn index(&mut self, item: BalItem, count: usize) -> Result<usize, BalError> {
        let (index, line) = self.integer_at(item)?;
        if index >= count {
            return Err(BalError::IndexOutOfRange {
                path: self.path.to_path_buf(),
                line,
                item,
                index,
                count,
            });
        }
        Ok(index)
    }

    /// A finite real number.
    #[inline]
    fn real(&mut self, item: BalItem) -> Result<f64, BalError> {
        const KIND: &str = "a real number";
        let (token, line) = self.expect(item)?;
        let value = std::str::from_utf8(token)
            .ok()
            .and_then(|s| s.parse::<f64>().ok())
            .ok_or_else(|| self.invalid(line, item, KIND, token))?;
        if !value.is_finite() {
            return Err(BalError::NonFinite {
                path: self.path.to_path_buf(),
                line,
                item,
                value,
            });
        }
        Ok(value)
    }
}

/// Writes `problem` to `path` in the BAL text format (bzip2-compressed when the name ends in
/// `.bz2`). Numbers are written in shortest round-trip form, so [`read_bal`] gives back exactly
/// the same values.
pub fn write_bal(path: impl AsRef<Path>, problem: &BalProblem) -> Result<(), BalError> {
    let path = path.as_ref();
    if let Err(reason) = problem.check() {
        return Err(BalError::InconsistentProblem {
            path: path.to_path_buf(),
            reason,
        });
    }
    let io = |source| BalError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = File::create(path).map_err(io)?;
    if is_bz2(path) {
        let mut encoder = bzip2::write::BzEncoder::new(
            BufWriter::with_capacity(1 << 16, file),
            bzip2::Compression::default(),
        );
        write_text(&mut encoder, problem).map_err(io)?;
        let mut inner = encoder.finish().map_err(io)?;
        inner.flush().map_err(io)
    } else {
        let mut out = BufWriter::with_capacity(1 << 16, file);
        write_text(&mut out, problem).map_err(io)?;
        out.flush().map_err(io)
    }
}

fn write_text(out: &mut impl Write, problem: &BalProblem) -> std::io::Result<()> {
    writeln!(
        out,
        "{} {} {}",
        problem.num_cameras,
        problem.num_points,
        problem.observations.len()
    )?;
    for o in &problem.observations {
        writeln!(
            out,
            "{} {}     {:e} {:e}",
            o.camera, o.point, o.xy[0], o.xy[1]
        )?;
    }
    for c in &problem.cameras {
        for v in c {
            writeln!(out, "{v:e}")?;
        }
    }
    for p in &problem.points {
        for v in p {
            writeln!(out, "{v:e}")?;
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    fn temp_path(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("factors-bal-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn read_text(name: &str, text: &str) -> Result<BalProblem, BalError> {
        let path = temp_path(name);
        std::fs::write(&path, text).unwrap();
        read_bal(&path)
    }

    /// 2 cameras, 2 points, 3 observations.
    fn valid_text() -> String {
        let mut s = String::from("2 2 3\n0 0 1.5 -2.5\n1 0 3.0 4.0\n1 1 -1e2 2E-1\n");
        for c in 0..2 {
            for k in 0..9 {
                s += &format!(
                    "{}\n",
                    0.1 * (c * 9 + k) as f64 + if k == 6 { 500.0 } else { 0.0 }
                );
            }
        }
        s += "1 2 -3\n4.5 5 -6\n";
        s
    }

    #[test]
    fn reads_valid_file() {
        let p = read_text("valid.txt", &valid_text()).unwrap();
        assert_eq!(
            (p.num_cameras, p.num_points, p.observations.len()),
            (2, 2, 3)
        );
        assert_eq!(
            p.observations[2],
            BalObservation {
                camera: 1,
                point: 1,
                xy: [-100.0, 0.2]
            }
        );
        assert_eq!(p.cameras[1][6], 0.1 * 15.0 + 500.0);
        assert_eq!(p.points[1], [4.5, 5.0, -6.0]);
    }

    #[test]
    fn round_trip_plain_and_bz2() {
        let p = read_text("rt-in.txt", &valid_text()).unwrap();
        for name in ["rt-out.txt", "rt-out.txt.bz2"] {
            let path = temp_path(name);
            write_bal(&path, &p).unwrap();
            let q = read_bal(&path).unwrap();
            assert_eq!(p, q, "{name}");
        }
        // Awkward values survive exactly.
        let mut r = p.clone();
        r.points[0] = [1e-300, -123456789.12345679, std::f64::consts::PI];
        let path = temp_path("rt-awkward.txt");
        write_bal(&path, &r).unwrap();
        assert_eq!(read_bal(&path).unwrap(), r);
    }

    #[test]
    fn missing_file_is_io_error() {
        let err = read_bal(temp_path("does-not-exist.txt")).unwrap_err();
        assert!(matches!(err, BalError::Io { .. }), "{err}");
        assert!(err.to_string().contains("does-not-exist.txt"));
    }

    #[test]
    fn truncated_file() {
        let text = valid_text();
        let cut = &text[..text.len() - 6]; // drops the last two coordinates
        let err = read_text("truncated.txt", cut).unwrap_err();
        match &err {
            BalError::Truncated { line, item, path } => {
                assert_eq!(*item, BalItem::PointCoordinate(1, 1));
                assert_eq!(*line, 24);
                assert!(path.ends_with("truncated.txt"));
            }
            other => panic!("unexpected {other}"),
        }
        assert!(err.to_string().contains("truncated.txt:24"), "{err}");
        let err = read_text("empty.txt", "").unwrap_err();
        assert!(matches!(
            err,
            BalError::Truncated {
                item: BalItem::NumCameras,
                line: 1,
                ..
            }
        ));
    }

    #[test]
    fn more_observations_declared_than_present() {
        // Header says 4 observations: the first camera parameters ("0", "0.1") are read as
        // camera and point indices.
        let text = valid_text().replacen("2 2 3", "2 2 4", 1);
        let err = read_text("too-many.txt", &text).unwrap_err();
        assert!(
            matches!(
                err,
                BalError::InvalidNumber {
                    item: BalItem::ObservationPoint(3),
                    line: 6,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn fewer_observations_declared_than_present() {
        let text = valid_text().replacen("2 2 3", "2 2 2", 1);
        let err = read_text("too-few.txt", &text).unwrap_err();
        assert!(matches!(err, BalError::TrailingData { .. }), "{err}");
        let text = valid_text() + "7\n";
        let err = read_text("trailing.txt", &text).unwrap_err();
        assert!(
            matches!(err, BalError::TrailingData { line: 25, .. }),
            "{err}"
        );
    }

    #[test]
    fn index_out_of_range() {
        let text = valid_text().replacen("1 1 -1e2", "1 2 -1e2", 1);
        let err = read_text("bad-point.txt", &text).unwrap_err();
        assert!(
            matches!(
                err,
                BalError::IndexOutOfRange {
                    item: BalItem::ObservationPoint(2),
                    index: 2,
                    count: 2,
                    line: 4,
                    ..
                }
            ),
            "{err}"
        );
        let text = valid_text().replacen("1 0 3.0", "5 0 3.0", 1);
        let err = read_text("bad-camera.txt", &text).unwrap_err();
        assert!(
            matches!(
                err,
                BalError::IndexOutOfRange {
                    item: BalItem::ObservationCamera(1),
                    line: 3,
                    ..
                }
            ),
            "{err}"
        );
        let text = valid_text().replacen("1 0 3.0", "-1 0 3.0", 1);
        let err = read_text("negative.txt", &text).unwrap_err();
        assert!(
            matches!(err, BalError::InvalidNumber { line: 3, .. }),
            "{err}"
        );
    }

    #[test]
    fn non_numbers_and_non_finite() {
        let text = valid_text().replacen("3.0 4.0", "3.0 abc", 1);
        let err = read_text("nan-token.txt", &text).unwrap_err();
        assert!(
            matches!(&err, BalError::InvalidNumber { item: BalItem::ObservationPixel(1, 1), line: 3, token, .. } if token == "abc"),
            "{err}"
        );
        let text = valid_text().replacen("2 2 3", "2 x 3", 1);
        let err = read_text("bad-header.txt", &text).unwrap_err();
        assert!(
            matches!(
                err,
                BalError::InvalidNumber {
                    item: BalItem::NumPoints,
                    line: 1,
                    ..
                }
            ),
            "{err}"
        );
        let text = valid_text().replacen("4.5 5 -6", "4.5 inf -6", 1);
        let err = read_text("inf.txt", &text).unwrap_err();
        assert!(
            matches!(
                err,
                BalError::NonFinite {
                    item: BalItem::PointCoordinate(1, 1),
                    line: 24,
                    ..
                }
            ),
            "{err}"
        );
        let text = valid_text().replacen("1.5 -2.5", "NaN -2.5", 1);
        let err = read_text("nan.txt", &text).unwrap_err();
        assert!(
            matches!(
                err,
                BalError::NonFinite {
                    item: BalItem::ObservationPixel(0, 0),
                    line: 2,
                    ..
                }
            ),
            "{err}"
        );
        let err = read_text("huge.txt", "99999999999999999999999 1 1\n").unwrap_err();
        assert!(
            matches!(
                err,
                BalError::InvalidNumber {
                    item: BalItem::NumCameras,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn inconsistent_header() {
        let err = read_text("no-cameras.txt", "0 2 1\n0 0 1 1\n").unwrap_err();
        assert!(matches!(err, BalError::InvalidHeader { .. }), "{err}");
        // Huge counts do not allocate: the file is simply truncated.
        let err = read_text("huge-counts.txt", "1000000000 1000000000 1000000000\n").unwrap_err();
        assert!(matches!(err, BalError::Truncated { .. }), "{err}");
    }

    #[test]
    fn bad_bz2_is_io_error() {
        let path = temp_path("not-really.txt.bz2");
        std::fs::write(&path, "2 2 3\n").unwrap();
        assert!(matches!(read_bal(&path).unwrap_err(), BalError::Io { .. }));
    }

    #[test]
    fn writer_rejects_inconsistent_problem() {
        let mut p = read_text("inc.txt", &valid_text()).unwrap();
        p.points.pop();
        let err = write_bal(temp_path("inc-out.txt"), &p).unwrap_err();
        assert!(matches!(err, BalError::InconsistentProblem { .. }), "{err}");
    }
}

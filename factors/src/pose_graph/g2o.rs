//! Reading and writing the g2o text format: `VERTEX_SE2`, `EDGE_SE2`, `VERTEX_SE3:QUAT`,
//! `EDGE_SE3:QUAT` (information as its upper triangle, row by row) and `FIX`.
//!
//! Blank lines and lines starting with `#` are skipped; any other tag is an error, as is a
//! line with the wrong number of fields or a non-finite number. Errors name the file and line.
//! Numbers are written with Rust's shortest round-trip formatting, so reading a written file
//! reproduces the graph exactly.

use std::fmt::Write as _;
use std::path::Path;

use super::graph::{Edge, Pose, PoseGraph, Vertex};
use factorgraph::lie::{Se2, Se3};
use factorgraph::value::BlockValue;

/// A g2o read or write failure.
#[derive(Debug, thiserror::Error)]
pub enum G2oError {
    /// The file could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A malformed line.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file (or the name given to [`parse_g2o`]).
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// Reads a g2o file.
pub fn read_g2o(path: impl AsRef<Path>) -> Result<PoseGraph, G2oError> {
    let path = path.as_ref();
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| G2oError::Io {
        file: file.clone(),
        source,
    })?;
    parse_g2o(&text, &file)
}

/// Parses g2o text; `file` names the source in error messages.
pub fn parse_g2o(text: &str, file: &str) -> Result<PoseGraph, G2oError> {
    let mut graph = PoseGraph::default();
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let content = raw.trim();
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let err = |message: String| G2oError::Parse {
            file: file.to_string(),
            line,
            message,
        };
        let mut fields = content.split_whitespace();
        let tag = fields.next().unwrap_or_default();
        let rest: Vec<&str> = fields.collect();
        let id = |s: &str| -> Result<usize, G2oError> {
            s.parse::<usize>()
                .map_err(|_| err(format!("{tag}: invalid vertex id {s:?}")))
        };
        let numbers = |fields: &[&str]| -> Result<Vec<f64>, G2oError> {
            fields
                .iter()
                .map(|s| match s.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(v),
                    _ => Err(err(format!("{tag}: invalid number {s:?}"))),
                })
                .collect()
        };
        let expect = |n: usize| -> Result<(), G2oError> {
            if rest.len() == n {
                Ok(())
            } else {
                Err(err(format!(
                    "{tag}: expected {n} fields after the tag, found {}",
                    rest.len()
                )))
            }
        };
        match tag {
            "VERTEX_SE2" => {
                expect(4)?;
                let v = numbers(&rest[1..])?;
                graph.vertices.push(Vertex {
                    id: id(rest[0])?,
                    pose: Pose::Se2(Se2::new(v[0], v[1], v[2])),
                });
            }
            "VERTEX_SE3:QUAT" => {
                expect(8)?;
                let v = numbers(&rest[1..])?;
                let pose = Se3::read(&v).map_err(|_| err(format!("{tag}: zero quaternion")))?;
                graph.vertices.push(Vertex {
                    id: id(rest[0])?,
                    pose: Pose::Se3(pose),
                });
            }
            "EDGE_SE2" => {
                expect(2 + 3 + 6)?;
                let v = numbers(&rest[2..])?;
                graph.edges.push(Edge {
                    from: id(rest[0])?,
                    to: id(rest[1])?,
                    measurement: Pose::Se2(Se2::new(v[0], v[1], v[2])),
                    information: symmetric_from_upper(&v[3..], 3),
                });
            }
            "EDGE_SE3:QUAT" => {
                expect(2 + 7 + 21)?;
                let v = numbers(&rest[2..])?;
                let measurement =
                    Se3::read(&v[..7]).map_err(|_| err(format!("{tag}: zero quaternion")))?;
                graph.edges.push(Edge {
                    from: id(rest[0])?,
                    to: id(rest[1])?,
                    measurement: Pose::Se3(measurement),
                    information: symmetric_from_upper(&v[7..], 6),
                });
            }
            "FIX" => {
                if rest.is_empty() {
                    return Err(err("FIX: expected at least one vertex id".into()));
                }
                for s in &rest {
                    graph.fixed.push(id(s)?);
                }
            }
            other => return Err(err(format!("unsupported tag {other:?}"))),
        }
    }
    if graph.dimension().is_err() {
        return Err(G2oError::Parse {
            file: file.to_string(),
            line: 0,
            message: "the file mixes SE(2) and SE(3) elements".into(),
        });
    }
    Ok(graph)
}

fn symmetric_from_upper(upper: &[f64], n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    let mut k = 0;
    for r in 0..n {
        for c in r..n {
            m[r * n + c] = upper[k];
            m[c * n + r] = upper[k];
            k += 1;
        }
    }
    m
}

/// The graph as g2o text (vertices, then edges, then `FIX` lines, each in stored order).
pub fn to_g2o_string(graph: &PoseGraph) -> String {
    let mut out = String::new();
    for v in &graph.vertices {
        match v.pose {
            Pose::Se2(p) => {
                let [x, y, theta] = p.to_storage();
                let _ = writeln!(out, "VERTEX_SE2 {} {x} {y} {theta}", v.id);
            }
            Pose::Se3(p) => {
                let _ = write!(out, "VERTEX_SE3:QUAT {}", v.id);
                for x in p.to_storage() {
                    let _ = write!(out, " {x}");
                }
                out.push('\n');
            }
        }
    }
    for e in &graph.edges {
        let (tag, n) = match &e.measurement {
            Pose::Se2(_) => ("EDGE_SE2", 3),
            Pose::Se3(_) => ("EDGE_SE3:QUAT", 6),
        };
        let meas = e.measurement.to_storage();
        let _ = write!(out, "{tag} {} {}", e.from, e.to);
        for x in meas {
            let _ = write!(out, " {x}");
        }
        for r in 0..n {
            for c in r..n {
                let _ = write!(
                    out,
                    " {}",
                    e.information.get(r * n + c).copied().unwrap_or(0.0)
                );
            }
        }
        out.push('\n');
    }
    for id in &graph.fixed {
        let _ = writeln!(out, "FIX {id}");
    }
    out
}

/// Writes the graph to a g2o file.
pub fn write_g2o(graph: &PoseGraph, path: impl AsRef<Path>) -> Result<(), G2oError> {
    let path = path.as_ref();
    std::fs::write(path, to_g2o_string(graph)).map_err(|source| G2oError::Io {
        file: path.display().to_string(),
        source,
    })
}

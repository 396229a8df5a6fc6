//! Command-line vocabulary of the runners, parsed one way: clap [`ValueEnum`]s mapped onto the
//! libraries' option enums, and the robust-loss specification ([`parse_loss_spec`]).
//!
//! The libraries stay free of command-line parsing; the names here are the runners' (and the
//! peer-comparison scripts') stable spellings.

use clap::ValueEnum;
use factorgraph::loss::{
    ArctanLoss, CauchyLoss, HuberLoss, LossSpec, SoftLOneLoss, TolerantLoss, TukeyLoss,
};
use factors::pose_graph::{Initialization, Objective};
use solvers::{FillReducingOrdering, LinearSolverKind, TrustRegionStrategy};
use thiserror::Error;

/// `--linear-solver`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LinearSolverArg {
    /// Schur complement, block-sparse Cholesky of the reduced system.
    SparseSchur,
    /// Schur complement, dense Cholesky of the reduced system.
    DenseSchur,
    /// Preconditioned conjugate gradients on the implicit Schur complement.
    IterativeSchur,
    /// Sparse Cholesky of the normal equations.
    #[value(alias = "sparse-normal-cholesky")]
    SparseCholesky,
    /// Dense Cholesky of the normal equations.
    #[value(alias = "dense-normal-cholesky")]
    DenseCholesky,
    /// Dense QR of the Jacobian.
    DenseQr,
}

impl From<LinearSolverArg> for LinearSolverKind {
    fn from(arg: LinearSolverArg) -> Self {
        match arg {
            LinearSolverArg::SparseSchur => Self::SparseSchur,
            LinearSolverArg::DenseSchur => Self::DenseSchur,
            LinearSolverArg::IterativeSchur => Self::IterativeSchur,
            LinearSolverArg::SparseCholesky => Self::SparseNormalCholesky,
            LinearSolverArg::DenseCholesky => Self::DenseNormalCholesky,
            LinearSolverArg::DenseQr => Self::DenseQr,
        }
    }
}

/// `--trust-region` / `--solver`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrustRegionArg {
    /// Levenberg-Marquardt.
    Lm,
    /// Powell's dogleg.
    Dogleg,
}

impl From<TrustRegionArg> for TrustRegionStrategy {
    fn from(arg: TrustRegionArg) -> Self {
        match arg {
            TrustRegionArg::Lm => Self::LevenbergMarquardt,
            TrustRegionArg::Dogleg => Self::Dogleg,
        }
    }
}

/// `--ordering`: fill-reducing ordering of the sparse factorisations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OrderingArg {
    /// Whichever of AMD and nested dissection gives the sparser factor.
    Auto,
    /// Approximate minimum degree.
    Amd,
    /// Nested dissection.
    Nd,
}

impl From<OrderingArg> for FillReducingOrdering {
    fn from(arg: OrderingArg) -> Self {
        match arg {
            OrderingArg::Auto => Self::Automatic,
            OrderingArg::Amd => Self::Amd,
            OrderingArg::Nd => Self::NestedDissection,
        }
    }
}

/// `--objective` of the pose-graph runner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ObjectiveArg {
    /// Full-information edges, g2o's χ².
    G2o,
    /// Isotropic chordal edges (SE-Sync's objective).
    Sesync,
}

impl From<ObjectiveArg> for Objective {
    fn from(arg: ObjectiveArg) -> Self {
        match arg {
            ObjectiveArg::G2o => Self::G2o,
            ObjectiveArg::Sesync => Self::SeSync,
        }
    }
}

/// `--init` of the pose-graph runner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InitializationArg {
    /// The file's vertex values.
    File,
    /// Composition along a spanning tree preferring odometry edges.
    Odometry,
    /// Chordal relaxation.
    Chordal,
}

impl From<InitializationArg> for Initialization {
    fn from(arg: InitializationArg) -> Self {
        match arg {
            InitializationArg::File => Self::File,
            InitializationArg::Odometry => Self::Odometry,
            InitializationArg::Chordal => Self::Chordal,
        }
    }
}

/// `--retraction` of the pose-graph runner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RetractionArg {
    /// `T · Exp(ξ)` (GTSAM).
    Group,
    /// `p + δp, q ⊗ Exp(δθ)` (VINS-Mono).
    Decoupled,
}

/// Why a loss specification was rejected; the message names the spec and lists the forms.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("invalid loss spec {spec:?}: {reason}; expected one of trivial, none, huber:A, soft_l1:A, cauchy:A, arctan:A, tukey:A (A > 0) or tolerant:A,B (A >= 0, B > 0)")]
pub struct LossSpecError {
    /// The specification given.
    pub spec: String,
    /// What is wrong with it.
    pub reason: LossSpecProblem,
}

/// What is wrong with a loss specification.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LossSpecProblem {
    /// No name before the parameters.
    #[error("empty loss name")]
    EmptyName,
    /// A name that is not a known kernel.
    #[error("unknown loss '{0}'")]
    UnknownName(String),
    /// A parameter that is not a finite number.
    #[error("parameter {0:?} is not a finite number")]
    NotANumber(String),
    /// The wrong number of parameters.
    #[error("'{name}' takes {expected} parameter(s), got {actual}")]
    WrongArity {
        /// The kernel.
        name: String,
        /// Parameters it takes.
        expected: usize,
        /// Parameters given.
        actual: usize,
    },
    /// A parameter out of the kernel's range.
    #[error("'{0}' needs a finite a > 0 (tolerant: a >= 0, b > 0)")]
    OutOfRange(String),
}

/// Parses a command-line loss (`huber:1.0`, `cauchy:0.5`, `soft_l1:1`, `arctan:1`,
/// `tolerant:a,b`, `tukey:a`, `trivial` / `none`; names are case-insensitive). The inverse of
/// [`LossSpec`]'s `Display`: `parse_loss_spec(&spec.to_string()) == Ok(spec)`.
///
/// ```
/// use benchmarks::cli::parse_loss_spec;
/// use factorgraph::LossFunction;
/// let huber = parse_loss_spec("huber:2").unwrap();
/// assert_eq!(huber.evaluate(9.0)[0], 2.0 * 2.0 * 3.0 - 4.0);
/// assert!(parse_loss_spec("huber:-1").is_err());
/// ```
pub fn parse_loss_spec(spec: &str) -> Result<LossSpec, LossSpecError> {
    let fail = |reason| LossSpecError {
        spec: spec.to_string(),
        reason,
    };
    let trimmed = spec.trim();
    let (name, args) = match trimmed.split_once(':') {
        Some((name, args)) => (name.trim(), Some(args)),
        None => (trimmed, None),
    };
    let name = name.to_ascii_lowercase();
    let mut params = Vec::new();
    for p in args.into_iter().flat_map(|a| a.split(',')) {
        let p = p.trim();
        match p.parse::<f64>() {
            Ok(v) if v.is_finite() => params.push(v),
            _ => return Err(fail(LossSpecProblem::NotANumber(p.to_string()))),
        }
    }
    let arity = |expected: usize| {
        if params.len() == expected && (expected > 0 || args.is_none()) {
            Ok(())
        } else {
            Err(fail(LossSpecProblem::WrongArity {
                name: name.clone(),
                expected,
                actual: params.len(),
            }))
        }
    };
    let range = || fail(LossSpecProblem::OutOfRange(name.clone()));
    match name.as_str() {
        "trivial" | "none" => arity(0).map(|()| LossSpec::Trivial),
        "huber" => {
            arity(1)?;
            HuberLoss::try_new(params[0])
                .map(LossSpec::Huber)
                .ok_or_else(range)
        }
        "soft_l1" | "softl1" | "soft_l_one" | "softlone" => {
            arity(1)?;
            SoftLOneLoss::try_new(params[0])
                .map(LossSpec::SoftLOne)
                .ok_or_else(range)
        }
        "cauchy" => {
            arity(1)?;
            CauchyLoss::try_new(params[0])
                .map(LossSpec::Cauchy)
                .ok_or_else(range)
        }
        "arctan" => {
            arity(1)?;
            ArctanLoss::try_new(params[0])
                .map(LossSpec::Arctan)
                .ok_or_else(range)
        }
        "tukey" => {
            arity(1)?;
            TukeyLoss::try_new(params[0])
                .map(LossSpec::Tukey)
                .ok_or_else(range)
        }
        "tolerant" => {
            arity(2)?;
            TolerantLoss::try_new(params[0], params[1])
                .map(LossSpec::Tolerant)
                .ok_or_else(range)
        }
        "" => Err(fail(LossSpecProblem::EmptyName)),
        other => Err(fail(LossSpecProblem::UnknownName(other.to_string()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn loss_specs_accept_all_forms() {
        let cases: [(&str, LossSpec); 10] = [
            ("trivial", LossSpec::Trivial),
            ("none", LossSpec::Trivial),
            ("huber:1.0", LossSpec::Huber(HuberLoss::new(1.0))),
            (" Cauchy : 0.5 ", LossSpec::Cauchy(CauchyLoss::new(0.5))),
            ("soft_l1:1", LossSpec::SoftLOne(SoftLOneLoss::new(1.0))),
            ("softlone:2e-1", LossSpec::SoftLOne(SoftLOneLoss::new(0.2))),
            ("arctan:1", LossSpec::Arctan(ArctanLoss::new(1.0))),
            (
                "tolerant:2, 0.5",
                LossSpec::Tolerant(TolerantLoss::new(2.0, 0.5)),
            ),
            (
                "tolerant:0,1",
                LossSpec::Tolerant(TolerantLoss::new(0.0, 1.0)),
            ),
            ("TUKEY:4.685", LossSpec::Tukey(TukeyLoss::new(4.685))),
        ];
        for (text, want) in cases {
            assert_eq!(parse_loss_spec(text), Ok(want), "{text}");
        }
    }

    #[test]
    fn loss_specs_round_trip_through_display() {
        let specs = [
            LossSpec::Trivial,
            LossSpec::Huber(HuberLoss::new(1.0)),
            LossSpec::Huber(HuberLoss::new(0.1 + 0.2)),
            LossSpec::SoftLOne(SoftLOneLoss::new(1e-7)),
            LossSpec::Cauchy(CauchyLoss::new(0.5)),
            LossSpec::Arctan(ArctanLoss::new(123.456)),
            LossSpec::Tolerant(TolerantLoss::new(2.0, 1.0 / 3.0)),
            LossSpec::Tukey(TukeyLoss::new(4.685)),
        ];
        for spec in specs {
            let text = spec.to_string();
            assert_eq!(parse_loss_spec(&text), Ok(spec), "{text}");
        }
    }

    #[test]
    fn bad_loss_specs_are_rejected() {
        let bad = [
            "",
            "   ",
            "huber",
            "huber:",
            "huber:abc",
            "huber:0",
            "huber:-1",
            "huber:nan",
            "huber:inf",
            "huber:1,2",
            "cauchy:1:2",
            "tukey:-0.5",
            "tolerant:1",
            "tolerant:-1,1",
            "tolerant:1,0",
            "tolerant:1,2,3",
            "trivial:1",
            "none:",
            "geman:1",
            ":1",
        ];
        for text in bad {
            let err = match parse_loss_spec(text) {
                Ok(l) => panic!("{text:?} was accepted as {l:?}"),
                Err(e) => e.to_string(),
            };
            assert!(err.contains("invalid loss spec"), "{text:?}: {err}");
            assert!(err.contains("huber:A"), "error lists accepted forms: {err}");
        }
    }

    #[derive(Parser)]
    struct Args {
        #[arg(long, value_enum, default_value = "sparse-schur")]
        linear_solver: LinearSolverArg,
        #[arg(long, value_parser = parse_loss_spec)]
        loss: Option<LossSpec>,
    }

    #[test]
    fn command_line_names_are_stable() {
        let args = Args::try_parse_from([
            "x",
            "--linear-solver",
            "dense-normal-cholesky",
            "--loss",
            "cauchy:1",
        ])
        .unwrap();
        assert_eq!(
            LinearSolverKind::from(args.linear_solver),
            LinearSolverKind::DenseNormalCholesky
        );
        assert_eq!(args.loss, Some(LossSpec::Cauchy(CauchyLoss::new(1.0))));
        let names: Vec<String> = LinearSolverArg::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_string()))
            .collect();
        assert_eq!(
            names,
            [
                "sparse-schur",
                "dense-schur",
                "iterative-schur",
                "sparse-cholesky",
                "dense-cholesky",
                "dense-qr"
            ]
        );
        assert!(Args::try_parse_from(["x", "--loss", "huber:-1"]).is_err());
    }
}

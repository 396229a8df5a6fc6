//! Block sizes known at compile time or at run time, and the one table that picks the Schur
//! kernels' instantiation for a problem.
//!
//! Every Schur kernel (elimination and S accumulation, back-substitution, the implicit product
//! `S p`, block inversion) is written once, generic over
//!
//! - the e-block size `E:` [`Dim`] — [`Const<N>`] when every eliminated block has size `N`
//!   (the loops over it unroll), [`Dyn`] otherwise;
//! - how f-block sizes are found, `FP:` [`FSizes`] — [`UniformF<N>`] when every f-block has size
//!   `N`, [`MixedF`] when they differ (each f-block's size is looked up in [`with_table_dim!`]'s
//!   list of compile-time sizes: a VINS window mixes poses (tangent 6), speed and biases (9) and
//!   a time offset (1)), [`DynamicF`] for plain run-time loops.
//!
//! [`dispatch_kernel!`] maps a problem's sizes to one instantiation (Ceres' generated
//! `SchurEliminator<kRowBlockSize, kEBlockSize, kFBlockSize>` specialisations play this role).

/// A block size: a compile-time constant or a run-time value.
pub(crate) trait Dim: Copy + Send + Sync + 'static {
    /// The dimension of a block of run-time size `size` (which a [`Const`] must equal).
    fn of(size: usize) -> Self;
    /// The size.
    fn value(self) -> usize;
}

/// A compile-time block size.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Const<const N: usize>;

impl<const N: usize> Dim for Const<N> {
    #[inline(always)]
    fn of(size: usize) -> Self {
        debug_assert_eq!(size, N, "block of size {size} given to a size-{N} kernel");
        Self
    }
    #[inline(always)]
    fn value(self) -> usize {
        N
    }
}

/// A run-time block size.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dyn(pub usize);

impl Dim for Dyn {
    #[inline(always)]
    fn of(size: usize) -> Self {
        Self(size)
    }
    #[inline(always)]
    fn value(self) -> usize {
        self.0
    }
}

/// How a kernel learns the size of an f-block (see the module header).
pub(crate) trait FSizes: Copy + Send + Sync + 'static {
    /// Look each f-block's size up in the table of compile-time sizes.
    const PER_BLOCK: bool;
    /// The size every f-block has, if the policy fixes one.
    const UNIFORM: Option<usize>;
    /// The dimension used when not [`FSizes::PER_BLOCK`].
    type D: Dim;
}

/// The size of f-block `f` (`sizes[f]`, or the policy's fixed size without a load).
#[inline(always)]
pub(crate) fn f_size<FP: FSizes>(sizes: &[usize], f: usize) -> usize {
    match FP::UNIFORM {
        Some(n) => n,
        None => sizes[f],
    }
}

/// Every f-block has size `N`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct UniformF<const N: usize>;

impl<const N: usize> FSizes for UniformF<N> {
    const PER_BLOCK: bool = false;
    const UNIFORM: Option<usize> = Some(N);
    type D = Const<N>;
}

/// F-block sizes differ: each is dispatched through [`with_table_dim!`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct MixedF;

impl FSizes for MixedF {
    const PER_BLOCK: bool = true;
    const UNIFORM: Option<usize> = None;
    type D = Dyn;
}

/// Run-time f-block sizes (the reference path).
#[derive(Debug, Clone, Copy)]
pub(crate) struct DynamicF;

impl FSizes for DynamicF {
    const PER_BLOCK: bool = false;
    const UNIFORM: Option<usize> = None;
    type D = Dyn;
}

/// Which kernels the Schur solvers run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) enum KernelChoice {
    /// The instantiation [`dispatch_kernel!`] picks for the problem's sizes.
    #[default]
    Specialized,
    /// Run-time sizes everywhere (the reference the specialised kernels are tested against).
    #[cfg_attr(not(test), allow(dead_code))]
    Dynamic,
}

/// Evaluates `$body` with `$d` bound to the [`Dim`] of a block of run-time size `$size`: a
/// [`Const`] for the sizes in this list (the one list of compile-time f-block sizes), [`Dyn`]
/// otherwise. `$body` is instantiated once per entry.
macro_rules! with_table_dim {
    ($size:expr, |$d:ident| $body:expr) => {{
        #[allow(unused_imports)]
        use $crate::linear::schur::sizes::{Const, Dyn};
        match $size {
            1 => {
                let $d = Const::<1>;
                $body
            }
            2 => {
                let $d = Const::<2>;
                $body
            }
            3 => {
                let $d = Const::<3>;
                $body
            }
            6 => {
                let $d = Const::<6>;
                $body
            }
            7 => {
                let $d = Const::<7>;
                $body
            }
            9 => {
                let $d = Const::<9>;
                $body
            }
            n => {
                let $d = Dyn(n);
                $body
            }
        }
    }};
}
pub(crate) use with_table_dim;

/// Evaluates `$body` with `$d` bound to the [`Dim`] of an f-block of size `$size` under the
/// f-size policy `$fp` ([`FSizes`]); the policy test is a compile-time constant.
macro_rules! with_f_dim {
    ($fp:ty, $size:expr, |$d:ident| $body:expr) => {{
        let size: usize = $size;
        if <$fp as $crate::linear::schur::sizes::FSizes>::PER_BLOCK {
            $crate::linear::schur::sizes::with_table_dim!(size, |$d| $body)
        } else {
            let $d = <<$fp as $crate::linear::schur::sizes::FSizes>::D as $crate::linear::schur::sizes::Dim>::of(size);
            $body
        }
    }};
}
pub(crate) use with_f_dim;

/// [`with_f_dim!`] for a pair of f-blocks (an S block `$sa × $sb`): under [`MixedF`] the pair is
/// compile-time sized when both sizes are equal and the second is [`Dyn`] otherwise (so the
/// table is not squared).
macro_rules! with_f_dims {
    ($fp:ty, $sa:expr, $sb:expr, |$a:ident, $b:ident| $body:expr) => {{
        let sb: usize = $sb;
        $crate::linear::schur::sizes::with_f_dim!($fp, $sa, |$a| {
            if !<$fp as $crate::linear::schur::sizes::FSizes>::PER_BLOCK {
                let $b = <<$fp as $crate::linear::schur::sizes::FSizes>::D as $crate::linear::schur::sizes::Dim>::of(sb);
                $body
            } else if sb == $crate::linear::schur::sizes::Dim::value($a) {
                let $b = $a;
                $body
            } else {
                let $b = $crate::linear::schur::sizes::Dyn(sb);
                $body
            }
        })
    }};
}
pub(crate) use with_f_dims;

/// Expands to `$kernel!(E, FP)` ([`Dim`], [`FSizes`] types) for a problem whose e-blocks all
/// have size `$uniform_e` and f-blocks all size `$uniform_f` (`None`: sizes differ), under the
/// [`KernelChoice`] `$choice`. The one dispatch table of the Schur kernels: the bundle-adjustment
/// sizes fully fixed, any other f sizes with a fixed e size per f-block through the table.
macro_rules! dispatch_kernel {
    ($choice:expr, $uniform_e:expr, $uniform_f:expr, $kernel:ident) => {{
        #[allow(unused_imports)]
        use $crate::linear::schur::sizes::{Const, Dyn, DynamicF, KernelChoice, MixedF, UniformF};
        let uniform_e: Option<usize> = $uniform_e;
        let uniform_f: Option<usize> = $uniform_f;
        match ($choice, uniform_e, uniform_f) {
            (KernelChoice::Dynamic, _, _) => $kernel!(Dyn, DynamicF),
            (_, Some(3), Some(9)) => $kernel!(Const<3>, UniformF<9>),
            (_, Some(3), Some(6)) => $kernel!(Const<3>, UniformF<6>),
            (_, Some(3), Some(7)) => $kernel!(Const<3>, UniformF<7>),
            (_, Some(3), Some(3)) => $kernel!(Const<3>, UniformF<3>),
            (_, Some(2), Some(3)) => $kernel!(Const<2>, UniformF<3>),
            (_, Some(1), Some(6)) => $kernel!(Const<1>, UniformF<6>),
            (_, Some(1), _) => $kernel!(Const<1>, MixedF),
            (_, Some(2), _) => $kernel!(Const<2>, MixedF),
            (_, Some(3), _) => $kernel!(Const<3>, MixedF),
            _ => $kernel!(Dyn, MixedF),
        }
    }};
}
pub(crate) use dispatch_kernel;

//! Support of the `traj-eval` runner and its bench: result tables, SVG plots and a synthetic
//! trajectory pair. The evaluation itself is [`vins::eval`].

pub mod error;
pub mod plot;
pub mod synthetic;
pub mod table;

pub use error::TrajEvalError;
pub use plot::{ate_over_time_svg, rpe_boxplot_svg, top_view_svg, PlotSeries};
pub use synthetic::synthetic_pair;
pub use table::{relative_error_table, results_table};

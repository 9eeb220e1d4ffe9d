//! The status of one curve in a run. The numeric codes are shared with the WGSL kernels.

use std::fmt;

/// Where a curve stands. Everything but `Running` is final: the curve is frozen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum Status {
    /// Still being advanced.
    Running = 0,
    /// Reached its end time.
    Done = 1,
    /// Vanished before its end time (area below the extinction threshold): an expected
    /// outcome of curve-shortening flow, not a failure.
    Extinct = 2,
    /// A coordinate or a diagnostic became NaN or infinite.
    NonFinite = 3,
    /// An edge fell below the collapse tolerance.
    EdgeCollapse = 4,
    /// The BGN system was singular (or a pivot was not positive definite).
    Singular = 5,
    /// The run was stopped before the curve reached its end time.
    Interrupted = 6,
    /// The polygon intersected itself at an output time (checked for curve diffusion,
    /// which does not keep curves embedded).
    SelfIntersection = 7,
}

impl Status {
    pub const ALL: [Status; 8] = [
        Status::Running,
        Status::Done,
        Status::Extinct,
        Status::NonFinite,
        Status::EdgeCollapse,
        Status::Singular,
        Status::Interrupted,
        Status::SelfIntersection,
    ];

    pub fn code(self) -> u32 {
        self as u32
    }

    pub fn from_code(code: u32) -> Option<Status> {
        Status::ALL.get(code as usize).copied()
    }

    /// A failure (as opposed to running, done, extinct or interrupted).
    pub fn is_failure(self) -> bool {
        matches!(
            self,
            Status::NonFinite | Status::EdgeCollapse | Status::Singular | Status::SelfIntersection
        )
    }

    /// The text used in output files: `done`, `extinct`, `failed: <reason>`, ...
    pub fn label(self) -> &'static str {
        match self {
            Status::Running => "running",
            Status::Done => "done",
            Status::Extinct => "extinct",
            Status::NonFinite => "failed: non-finite value",
            Status::EdgeCollapse => "failed: edge collapsed",
            Status::Singular => "failed: singular system",
            Status::Interrupted => "interrupted",
            Status::SelfIntersection => "failed: self-intersection",
        }
    }

    /// Parses [`Status::label`].
    pub fn from_label(s: &str) -> Option<Status> {
        Status::ALL.into_iter().find(|st| st.label() == s)
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

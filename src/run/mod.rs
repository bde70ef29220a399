//! A run: the initial or resumed state, the time loop in named stages, diagnostics,
//! progress and stop requests.
//!
//! Imports every layer below it.
pub mod clock;
pub mod diagnostics;
pub mod progress;
pub mod resume;
pub mod stop;
pub mod time_loop;

//! PETSc error codes turned into readable errors.
use super::ffi;
use std::ffi::CStr;
use std::os::raw::c_char;

/// A failed PETSc call: which function, PETSc's code and its message.
#[derive(Debug, thiserror::Error)]
pub enum PetscError {
    #[error("PETSc {call} failed with error {code}: {message}")]
    Call {
        call: &'static str,
        code: i32,
        message: String,
    },
    #[error("invalid argument for PETSc: {0}")]
    Invalid(String),
    #[error(transparent)]
    NotConverged(#[from] super::NotConverged),
}

impl PetscError {
    pub(crate) fn invalid(what: &str) -> Self {
        PetscError::Invalid(what.to_string())
    }
}

pub type Result<T> = std::result::Result<T, PetscError>;

/// Turns a PETSc return code into `Ok` or a [`PetscError::Call`] naming `call`.
pub(crate) fn check(call: &'static str, code: ffi::PetscErrorCode) -> Result<()> {
    if code == 0 {
        return Ok(());
    }
    let mut text: *const c_char = std::ptr::null();
    let mut specific: *mut c_char = std::ptr::null_mut();
    // SAFETY: PetscErrorMessage stores in `text` a pointer to a static string for the
    // code and in `specific` one to PETSc's buffer holding the message of the error that
    // started the chain (set by SETERRQ); both are copied before any other PETSc call.
    let message = unsafe {
        if ffi::PetscErrorMessage(code, &mut text, &mut specific) == 0 && !text.is_null() {
            let general = CStr::from_ptr(text).to_string_lossy().trim().to_string();
            let detail = if specific.is_null() {
                String::new()
            } else {
                CStr::from_ptr(specific)
                    .to_string_lossy()
                    .trim()
                    .to_string()
            };
            match (general.is_empty(), detail.is_empty()) {
                (_, true) => general,
                (true, false) => detail,
                (false, false) => format!("{general}: {detail}"),
            }
        } else {
            "unknown PETSc error".to_string()
        }
    };
    Err(PetscError::Call {
        call,
        code,
        message,
    })
}

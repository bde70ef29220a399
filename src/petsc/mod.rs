//! A thin, safe binding to the parts of PETSc the linear solves use. Imports nothing else
//! of the crate; every `unsafe` block of the crate is here.
//!
//! `build.rs` runs bindgen on `petscksp.h` (found by `pkg-config PETSc`); the raw
//! declarations live in [`ffi`]. Everything else here wraps them in RAII types whose
//! methods return [`Result`]: [`Petsc`] (initialise/finalise), [`Vector`], [`Matrix`] (from
//! checked [`Rows`]), [`SymmetricOperator`] (CG's product with a symmetric matrix) and
//! [`Ksp`] (with its PC). Every `unsafe` block of the crate that touches PETSc is in
//! this module, each with a `SAFETY:` comment.
//!
//! The lifecycle follows the PETSc tutorials: create, set the case's defaults,
//! `SetFromOptions` last (so `-ksp_type`, `-pc_type`, ... on the command line win),
//! solve, check the converged reason, destroy in reverse order (by `Drop`).

#[allow(
    non_upper_case_globals,
    non_camel_case_types,
    non_snake_case,
    dead_code,
    unnecessary_transmutes,
    clippy::all
)]
pub mod ffi {
    include!(concat!(env!("OUT_DIR"), "/petsc_bindings.rs"));
}

mod error;
mod ksp;
mod mat;
mod projected_pc;
mod symmetric;
mod upper_triangle;
mod vec;

pub use error::{PetscError, Result};
pub use ksp::{KrylovOperator, Ksp, NotConverged, SolveInfo, SolveParams};
pub(crate) use mat::all_ranks_agree;
pub use mat::{Matrix, Rows};
pub use symmetric::SymmetricOperator;
pub use vec::Vector;

use mpi::environment::Universe;
use std::cell::RefCell;
use std::collections::HashSet;
use std::ffi::{CStr, CString};
use std::marker::PhantomData;
use std::os::raw::c_char;
use std::sync::atomic::{AtomicBool, Ordering};

/// PETSc's global index type (32-bit in the Debian build).
pub type Index = ffi::PetscInt;

/// An MPI communicator handle as PETSc takes it, made only from a live rsmpi
/// communicator while PETSc is initialised.
///
/// Every PETSc object is created on a `Comm<'a>` and carries its lifetime, so the borrow
/// checker keeps it from outliving [`Petsc`] (whose drop calls `PetscFinalize`) or the
/// communicator. Both crates declare OpenMPI's `ompi_communicator_t*` separately; the
/// pointer is the same.
///
/// Objects go before PETSc:
/// ```no_run
/// use isph::petsc::{Comm, Petsc, Vector};
/// use mpi::traits::*;
/// let universe = mpi::initialize().unwrap();
/// let world = universe.world();
/// let petsc = Petsc::initialize(&universe, &["example".to_string()]).unwrap();
/// let vector = Vector::new(Comm::new(&petsc, &world), 4, 4 * world.size() as usize).unwrap();
/// drop(vector);
/// drop(petsc);
/// drop(universe);
/// ```
/// and finalising PETSc while one lives does not compile:
/// ```compile_fail,E0505
/// use isph::petsc::{Comm, Petsc, Vector};
/// use mpi::traits::*;
/// let universe = mpi::initialize().unwrap();
/// let world = universe.world();
/// let petsc = Petsc::initialize(&universe, &["example".to_string()]).unwrap();
/// let vector = Vector::new(Comm::new(&petsc, &world), 4, 4 * world.size() as usize).unwrap();
/// drop(petsc);
/// drop(vector);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct Comm<'a> {
    raw: ffi::MPI_Comm,
    size: usize,
    alive: PhantomData<&'a ()>,
}

impl<'a> Comm<'a> {
    /// The handle of `comm` for objects that live no longer than `petsc` and `comm`.
    pub fn new<C: mpi::topology::Communicator>(_petsc: &'a Petsc<'_>, comm: &'a C) -> Comm<'a> {
        Comm {
            raw: comm.as_raw().0 as ffi::MPI_Comm,
            size: comm.size() as usize,
            alive: PhantomData,
        }
    }

    pub(crate) fn raw(self) -> ffi::MPI_Comm {
        self.raw
    }

    /// This process alone (MPI_COMM_SELF), for sequential objects of the same lifetime.
    pub(crate) fn self_comm(self) -> Comm<'a> {
        // SAFETY: reads rsmpi's handle of the predefined MPI_COMM_SELF, which is valid
        // while MPI is initialised: `self` borrows the Petsc guard, which borrows the
        // rsmpi universe.
        let raw = unsafe { mpi::ffi::RSMPI_COMM_SELF };
        Comm {
            raw: raw.0 as ffi::MPI_Comm,
            size: 1,
            alive: PhantomData,
        }
    }

    /// Number of processes in the communicator.
    pub fn size(self) -> usize {
        self.size
    }
}

/// Guard for an initialised PETSc: `PetscFinalize` runs on drop. At most one is made per
/// process, and it borrows the rsmpi [`Universe`] that initialised MPI (PETSc leaves MPI
/// finalisation to it), so it cannot outlive MPI.
pub struct Petsc<'u> {
    // Keeps the argument strings alive for as long as PETSc may look at them.
    _args: Vec<CString>,
    _argv: Vec<*mut c_char>,
    /// Options set by [`Petsc::set_default_option`] (without the leading '-'): ours, so
    /// [`Petsc::unused_options`] does not report them.
    defaults: RefCell<HashSet<String>>,
    universe: PhantomData<&'u Universe>,
}

/// Set by the first [`Petsc::initialize`]: PETSc is initialised once per process (a second
/// PetscInitialize would return at once, and the first guard's drop would finalise PETSc
/// under the second's objects).
static INITIALIZED: AtomicBool = AtomicBool::new(false);

impl<'u> Petsc<'u> {
    /// Initialises PETSc with `args` as its command line (program name first), on the MPI
    /// that `universe` started. Only once per process: a second call is an error.
    ///
    /// `PETSC_OPTIONS` from the environment is read by PETSc itself.
    pub fn initialize(_universe: &'u Universe, args: &[String]) -> Result<Petsc<'u>> {
        if INITIALIZED.swap(true, Ordering::SeqCst) {
            return Err(PetscError::invalid(
                "PETSc is initialised once per process, and it was already",
            ));
        }
        let args: Vec<CString> = args
            .iter()
            .map(|a| {
                CString::new(a.as_str())
                    .map_err(|_| PetscError::invalid("argument holds a NUL byte"))
            })
            .collect::<Result<_>>()?;
        let mut argv: Vec<*mut c_char> = args.iter().map(|a| a.as_ptr() as *mut c_char).collect();
        argv.push(std::ptr::null_mut());
        let mut argc = args.len() as std::os::raw::c_int;
        let mut argv_ptr = argv.as_mut_ptr();
        // SAFETY: argc/argv describe NUL-terminated strings that outlive the PETSc session
        // (they are stored in the returned guard); MPI is initialised by the caller.
        let code = unsafe {
            ffi::PetscInitialize(&mut argc, &mut argv_ptr, std::ptr::null(), std::ptr::null())
        };
        error::check("PetscInitialize", code)?;
        // PETSc's tracebacks are kept only on request (ISPH_PETSC_TRACEBACK=1), for debugging.
        if std::env::var_os("ISPH_PETSC_TRACEBACK").is_none() {
            // SAFETY: installs PETSc's own "return the code" handler so errors come back to
            // us as codes instead of being printed as tracebacks; PETSc is initialised.
            let code = unsafe {
                ffi::PetscPushErrorHandler(Some(ffi::PetscReturnErrorHandler), std::ptr::null_mut())
            };
            error::check("PetscPushErrorHandler", code)?;
        }
        Ok(Petsc {
            _args: args,
            _argv: argv,
            defaults: RefCell::default(),
            universe: PhantomData,
        })
    }

    /// The PETSc version string, e.g. "Petsc Release Version 3.18.5, ...".
    pub fn version(&self) -> Result<String> {
        let mut buffer = vec![0 as c_char; 256];
        // SAFETY: the buffer is writable for its whole length, which we pass.
        let code = unsafe { ffi::PetscGetVersion(buffer.as_mut_ptr(), buffer.len()) };
        error::check("PetscGetVersion", code)?;
        // SAFETY: PETSc NUL-terminates within the given length.
        Ok(unsafe { CStr::from_ptr(buffer.as_ptr()) }
            .to_string_lossy()
            .into_owned())
    }

    /// True if `name` (e.g. "-sub_pc_type") is in the options database.
    pub fn has_option(&self, name: &str) -> Result<bool> {
        let name = CString::new(name).map_err(|_| PetscError::invalid("option holds NUL"))?;
        let mut found = ffi::PetscBool::PETSC_FALSE;
        // SAFETY: a NULL options object means the global database; `found` is writable.
        let code = unsafe {
            ffi::PetscOptionsHasName(
                std::ptr::null_mut(),
                std::ptr::null(),
                name.as_ptr(),
                &mut found,
            )
        };
        error::check("PetscOptionsHasName", code)?;
        Ok(found == ffi::PetscBool::PETSC_TRUE)
    }

    /// Sets `name` to `value` in the global options database unless the user already did.
    pub fn set_default_option(&self, name: &str, value: &str) -> Result<()> {
        if self.has_option(name)? {
            return Ok(());
        }
        self.defaults
            .borrow_mut()
            .insert(name.trim_start_matches('-').to_string());
        let name = CString::new(name).map_err(|_| PetscError::invalid("option holds NUL"))?;
        let value = CString::new(value).map_err(|_| PetscError::invalid("value holds NUL"))?;
        // SAFETY: both strings are NUL-terminated and live across the call.
        let code = unsafe {
            ffi::PetscOptionsSetValue(std::ptr::null_mut(), name.as_ptr(), value.as_ptr())
        };
        error::check("PetscOptionsSetValue", code)
    }

    /// The options given on the command line or in `PETSC_OPTIONS` that nothing has read
    /// so far (PetscOptionsLeftGet), e.g. a misspelt `-pc_typ`, or `-ksp_monitor` in a
    /// WCSPH run, as "-name" or "-name value". Left out: our own defaults, and the options
    /// PETSc 3.18 reads only in PetscFinalize ([`READ_AT_FINALIZE`]). An option the
    /// case's defaults were checked against counts as read, even if its PC never reads it.
    pub fn unused_options(&self) -> Result<Vec<String>> {
        let defaults = self.defaults.borrow();
        Ok(self
            .options_left()?
            .into_iter()
            .filter(|(name, _)| {
                !(defaults.contains(name) || READ_AT_FINALIZE.contains(&name.as_str()))
            })
            .map(|(name, value)| match value {
                Some(value) => format!("-{name} {value}"),
                None => format!("-{name}"),
            })
            .collect())
    }

    /// Every option in the database that nothing has read so far, as (name without the
    /// leading '-', value).
    pub fn options_left(&self) -> Result<Vec<(String, Option<String>)>> {
        let mut count: Index = 0;
        let mut names: *mut *mut c_char = std::ptr::null_mut();
        let mut values: *mut *mut c_char = std::ptr::null_mut();
        // SAFETY: a NULL options object means the global database; PETSc allocates the
        // two arrays of `count` strings, which are read here and handed back below.
        let code = unsafe {
            ffi::PetscOptionsLeftGet(std::ptr::null_mut(), &mut count, &mut names, &mut values)
        };
        error::check("PetscOptionsLeftGet", code)?;
        let mut left = Vec::new();
        for k in 0..count.max(0) as usize {
            // SAFETY: both arrays hold `count` entries; names are NUL-terminated strings,
            // values NUL-terminated or NULL (an option without a value).
            let (name, value) = unsafe {
                let value = *values.add(k);
                (
                    CStr::from_ptr(*names.add(k)).to_string_lossy().into_owned(),
                    (!value.is_null())
                        .then(|| CStr::from_ptr(value).to_string_lossy().into_owned()),
                )
            };
            left.push((name.trim_start_matches('-').to_string(), value));
        }
        // SAFETY: returns the arrays PetscOptionsLeftGet allocated, once.
        let code = unsafe {
            ffi::PetscOptionsLeftRestore(std::ptr::null_mut(), &mut count, &mut names, &mut values)
        };
        error::check("PetscOptionsLeftRestore", code)?;
        Ok(left)
    }

    /// Gives every unprefixed solver option not read so far (`-ksp_*`, `-pc_*`, `-sub_*`,
    /// `-mg_*`) to the solver of options `prefix`, as if it had been given under that
    /// prefix (unless that was given too), and returns the (old, new) names.
    pub fn prefix_solver_options(&self, prefix: &str) -> Result<Vec<(String, String)>> {
        const SOLVER_OPTIONS: [&str; 4] = ["ksp_", "pc_", "sub_", "mg_"];
        let mut moved = Vec::new();
        for (name, value) in self.options_left()? {
            if !SOLVER_OPTIONS.iter().any(|start| name.starts_with(start)) {
                continue;
            }
            let (old, new) = (format!("-{name}"), format!("-{prefix}{name}"));
            if self.has_option(&new)? {
                continue;
            }
            self.rename_option(&old, &new, value.as_deref())?;
            moved.push((old, new));
        }
        Ok(moved)
    }

    /// Moves the option `-from` to `-to` (its value with it) in the global database, as
    /// if it had been given under that name.
    pub fn rename_option(&self, from: &str, to: &str, value: Option<&str>) -> Result<()> {
        let from = CString::new(from).map_err(|_| PetscError::invalid("option holds NUL"))?;
        let to = CString::new(to).map_err(|_| PetscError::invalid("option holds NUL"))?;
        let value = value
            .map(CString::new)
            .transpose()
            .map_err(|_| PetscError::invalid("value holds NUL"))?;
        // SAFETY: the strings are NUL-terminated and live across the calls; a NULL value
        // sets an option without one; NULL options mean the global database.
        unsafe {
            error::check(
                "PetscOptionsSetValue",
                ffi::PetscOptionsSetValue(
                    std::ptr::null_mut(),
                    to.as_ptr(),
                    value.as_ref().map_or(std::ptr::null(), |v| v.as_ptr()),
                ),
            )?;
            error::check(
                "PetscOptionsClearValue",
                ffi::PetscOptionsClearValue(std::ptr::null_mut(), from.as_ptr()),
            )
        }
    }
}

/// Options that PETSc 3.18 reads only in PetscFinalize (or, for `-checkstack`, only in
/// debug builds), so they are still unread before it: seen by running with each.
pub const READ_AT_FINALIZE: &[&str] = &["options_left", "options_view", "checkstack"];

impl Drop for Petsc<'_> {
    fn drop(&mut self) {
        // SAFETY: every PETSc object is owned by a guard that borrows this one through
        // its `Comm<'a>`, so all are dropped by now; this is the process's only guard, so
        // `PetscFinalize` is called once; MPI is still initialised (we borrow the universe).
        unsafe {
            ffi::PetscFinalize();
        }
    }
}

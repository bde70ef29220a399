//! Krylov solver (KSP) with its preconditioner (PC).
use super::error::{check, PetscError, Result};
use super::{ffi, Index, Matrix, SymmetricOperator, Vector};
use std::ffi::{CStr, CString};
use std::marker::PhantomData;

/// What the solve is asked to do; applied before `KSPSetFromOptions`, so the PETSc
/// command line overrides any of it.
#[derive(Debug, Clone)]
pub struct SolveParams {
    /// KSP type, e.g. "cg".
    pub ksp_type: String,
    /// PC type, e.g. "none", "jacobi", "icc", "bjacobi", "gamg", "hypre".
    pub pc_type: String,
    pub rtol: f64,
    pub atol: f64,
    pub max_iterations: usize,
    /// Start from the vector passed in instead of zero.
    pub initial_guess_nonzero: bool,
    /// Measure `rtol` on the unpreconditioned residual ‖b - A x‖ instead of the KSP's
    /// default norm (the preconditioned one for CG).
    pub unpreconditioned_norm: bool,
    /// Prefix of this solver's PETSc options (KSPSetOptionsPrefix), e.g. "viscous_" for
    /// `-viscous_ksp_type`; None reads the unprefixed `-ksp_*` and `-pc_*`.
    pub options_prefix: Option<String>,
}

/// Outcome of a converged solve.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveInfo {
    pub iterations: usize,
    /// Final residual norm as KSP measures it (preconditioned for left PC in CG's default).
    pub residual: f64,
    /// ‖b - A x‖ / ‖b‖ of the returned x (‖A x‖ for b = 0), computed after the solve
    /// with the KSP's operator: the accuracy reached, comparable whatever the
    /// preconditioner and norm.
    pub true_residual: f64,
    /// The norm `residual` and the tolerance are measured in (KSPGetNormType), e.g.
    /// "preconditioned" or "unpreconditioned".
    pub norm: &'static str,
    /// The `KSPConvergedReason` value (> 0).
    pub reason: i32,
    pub reason_name: &'static str,
}

/// `KSP_CONVERGED_ITS`: the iteration count was reached without a convergence test.
const CONVERGED_ITS: i32 = 4;
/// `KSP_DIVERGED_NANORINF`.
const DIVERGED_NANORINF: i32 = -9;

impl SolveInfo {
    /// The solve stopped at its iteration count without testing a tolerance
    /// (CONVERGED_ITS: `-ksp_norm_type none`, `-ksp_type preonly`).
    pub fn tested_no_tolerance(&self) -> bool {
        self.reason == CONVERGED_ITS
    }
}

/// KSPSolve returned without converging (it does not fail by itself).
#[derive(Debug, Clone, thiserror::Error)]
#[error("linear solve did not converge: {reason_name} ({reason}) after {iterations} iterations, residual {residual:e}")]
pub struct NotConverged {
    pub reason: i32,
    pub reason_name: &'static str,
    pub iterations: usize,
    pub residual: f64,
}

/// The matrix the Krylov method multiplies by.
#[derive(Clone, Copy)]
pub enum KrylovOperator<'a> {
    /// An assembled AIJ matrix (PETSc's MatMult).
    Assembled(&'a Matrix<'a>),
    /// The shell product of [`SymmetricOperator`].
    Symmetric(&'a SymmetricOperator<'a>),
}

/// A KSP with its PC, configured once and reused for every step's matrix.
pub struct Ksp<'a> {
    raw: ffi::KSP,
    /// The PC configured from the options, when the KSP's own is the shell of
    /// [`Ksp::project_constant_before_preconditioner`] (which owns it).
    projected: Option<ffi::PC>,
    alive: PhantomData<super::Comm<'a>>,
}

fn c_string(text: &str) -> Result<CString> {
    CString::new(text).map_err(|_| PetscError::invalid("string holds a NUL byte"))
}

/// Name of a `KSPConvergedReason` value.
pub fn reason_name(reason: i32) -> &'static str {
    match reason {
        1 => "CONVERGED_RTOL_NORMAL",
        9 => "CONVERGED_ATOL_NORMAL",
        2 => "CONVERGED_RTOL",
        3 => "CONVERGED_ATOL",
        CONVERGED_ITS => "CONVERGED_ITS",
        5 => "CONVERGED_CG_NEG_CURVE",
        6 => "CONVERGED_CG_CONSTRAINED",
        7 => "CONVERGED_STEP_LENGTH",
        8 => "CONVERGED_HAPPY_BREAKDOWN",
        0 => "CONVERGED_ITERATING",
        -2 => "DIVERGED_NULL",
        -3 => "DIVERGED_ITS",
        -4 => "DIVERGED_DTOL",
        -5 => "DIVERGED_BREAKDOWN",
        -6 => "DIVERGED_BREAKDOWN_BICG",
        -7 => "DIVERGED_NONSYMMETRIC",
        -8 => "DIVERGED_INDEFINITE_PC",
        DIVERGED_NANORINF => "DIVERGED_NANORINF",
        -10 => "DIVERGED_INDEFINITE_MAT",
        -11 => "DIVERGED_PC_FAILED",
        _ => "UNKNOWN_REASON",
    }
}

/// Name of a `KSPNormType` value, as `-ksp_norm_type` spells it.
fn norm_name(norm: ffi::KSPNormType) -> &'static str {
    match norm {
        ffi::KSPNormType_KSP_NORM_NONE => "none",
        ffi::KSPNormType_KSP_NORM_PRECONDITIONED => "preconditioned",
        ffi::KSPNormType_KSP_NORM_UNPRECONDITIONED => "unpreconditioned",
        ffi::KSPNormType_KSP_NORM_NATURAL => "natural",
        _ => "default",
    }
}

/// `residual / rhs`, or `residual` itself for `rhs = 0` (a zero b). A NaN in either
/// gives NaN: a comparison such as `rhs > 0` alone would turn it into a finite number.
fn relative_to(residual: f64, rhs: f64) -> f64 {
    if rhs > 0.0 || rhs.is_nan() {
        residual / rhs
    } else {
        residual
    }
}

impl<'a> Ksp<'a> {
    /// Creates the solver on `comm`, applies `params`, then `KSPSetFromOptions`.
    pub fn new(comm: super::Comm<'a>, params: &SolveParams) -> Result<Ksp<'a>> {
        let mut raw: ffi::KSP = std::ptr::null_mut();
        // SAFETY: `raw` receives a new KSP owned by the returned guard.
        check("KSPCreate", unsafe { ffi::KSPCreate(comm.raw(), &mut raw) })?;
        let ksp = Ksp {
            raw,
            projected: None,
            alive: PhantomData,
        };
        let ksp_type = c_string(&params.ksp_type)?;
        let pc_type = c_string(&params.pc_type)?;
        let guess = if params.initial_guess_nonzero {
            ffi::PetscBool::PETSC_TRUE
        } else {
            ffi::PetscBool::PETSC_FALSE
        };
        // SAFETY: `ksp.raw` is valid; strings are NUL-terminated and outlive the calls;
        // KSPGetPC returns a PC owned by the KSP (not destroyed by us).
        unsafe {
            check("KSPSetType", ffi::KSPSetType(ksp.raw, ksp_type.as_ptr()))?;
            check(
                "KSPSetTolerances",
                ffi::KSPSetTolerances(
                    ksp.raw,
                    params.rtol,
                    params.atol,
                    1e50,
                    Index::try_from(params.max_iterations).map_err(|_| {
                        PetscError::invalid("max_iterations exceeds PETSc's integer range")
                    })?,
                ),
            )?;
            check(
                "KSPSetInitialGuessNonzero",
                ffi::KSPSetInitialGuessNonzero(ksp.raw, guess),
            )?;
            if params.unpreconditioned_norm {
                check(
                    "KSPSetNormType",
                    ffi::KSPSetNormType(ksp.raw, ffi::KSPNormType_KSP_NORM_UNPRECONDITIONED),
                )?;
            }
            let mut pc: ffi::PC = std::ptr::null_mut();
            check("KSPGetPC", ffi::KSPGetPC(ksp.raw, &mut pc))?;
            check("PCSetType", ffi::PCSetType(pc, pc_type.as_ptr()))?;
            if let Some(prefix) = &params.options_prefix {
                let prefix = c_string(prefix)?;
                // PETSc copies the prefix; the KSP passes it on to its PC.
                check(
                    "KSPSetOptionsPrefix",
                    ffi::KSPSetOptionsPrefix(ksp.raw, prefix.as_ptr()),
                )?;
            }
            check("KSPSetFromOptions", ffi::KSPSetFromOptions(ksp.raw))?;
        }
        Ok(ksp)
    }

    /// Hands the preconditioner configured so far only residuals with the constant
    /// removed (r - mean(r)), by a shell PC around it ([`super::projected_pc`]); for a
    /// singular operator with the constant null space attached, so that CG's
    /// preconditioner is P B P. Call it before the first [`Ksp::set_operators`]. The
    /// preconditioner keeps its type and options, and [`Ksp::pc_type`] and
    /// [`Ksp::preconditioner_description`] name it.
    pub fn project_constant_before_preconditioner(&mut self) -> Result<()> {
        if self.projected.is_none() {
            // SAFETY: `self.raw` is valid, configured in `Ksp::new`, and without operators
            // (this borrow is exclusive and set_operators is documented to come after).
            self.projected = Some(unsafe { super::projected_pc::project_before(self.raw)? });
        }
        Ok(())
    }

    /// The PC configured from the options (inside the projecting shell, if any).
    ///
    /// # Safety
    /// The returned PC is owned by this KSP and valid while it lives.
    unsafe fn configured_pc(&self) -> Result<ffi::PC> {
        if let Some(pc) = self.projected {
            return Ok(pc);
        }
        let mut pc: ffi::PC = std::ptr::null_mut();
        // SAFETY: the KSP is valid; KSPGetPC lends its PC.
        check("KSPGetPC", unsafe { ffi::KSPGetPC(self.raw, &mut pc) })?;
        Ok(pc)
    }

    /// Uses `matrix` as operator and preconditioning matrix for the next solves. A KSP
    /// cannot change the local sizes of its operator: create a new one for that.
    pub fn set_operator(&mut self, matrix: &Matrix) -> Result<()> {
        self.set_operators(KrylovOperator::Assembled(matrix), matrix)
    }

    /// Uses `operator` for the Krylov iterations and `preconditioning` to build the
    /// preconditioner from (the same A, or an approximation of it), for the next solves.
    pub fn set_operators(
        &mut self,
        operator: KrylovOperator,
        preconditioning: &Matrix,
    ) -> Result<()> {
        let amat = match operator {
            KrylovOperator::Assembled(matrix) => matrix.raw,
            KrylovOperator::Symmetric(shell) => shell.raw,
        };
        // SAFETY: KSP takes its own references to both, so they may be dropped after.
        check("KSPSetOperators", unsafe {
            ffi::KSPSetOperators(self.raw, amat, preconditioning.raw)
        })
    }

    /// With `reuse`, keeps the preconditioner already built through later
    /// [`Ksp::set_operators`] calls (KSPSetReusePreconditioner): the next solves apply it
    /// to the new operator. The operator's local sizes must not change.
    pub fn set_reuse_preconditioner(&mut self, reuse: bool) -> Result<()> {
        let flag = if reuse {
            ffi::PetscBool::PETSC_TRUE
        } else {
            ffi::PetscBool::PETSC_FALSE
        };
        // SAFETY: `self.raw` is valid.
        check("KSPSetReusePreconditioner", unsafe {
            ffi::KSPSetReusePreconditioner(self.raw, flag)
        })
    }

    /// Builds the preconditioner for the current operator (KSPSetUp, and KSPSetUpOnBlocks
    /// so that block preconditioners factor their blocks here too), so its cost can be
    /// timed apart from the iterations.
    pub fn set_up(&mut self) -> Result<()> {
        // SAFETY: `self.raw` is valid and has operators.
        check("KSPSetUp", unsafe { ffi::KSPSetUp(self.raw) })?;
        // SAFETY: as above, after KSPSetUp.
        check("KSPSetUpOnBlocks", unsafe {
            ffi::KSPSetUpOnBlocks(self.raw)
        })
    }

    /// Solves A x = b; `x` holds the initial guess if nonzero guesses are enabled.
    /// A negative converged reason is returned as [`NotConverged`], never as a solution,
    /// and so is a converged one whose true residual is not finite (reported as
    /// DIVERGED_NANORINF: a method that stops without a test, like `preonly`, would
    /// otherwise hand it on).
    pub fn solve(&mut self, b: &Vector, x: &mut Vector) -> Result<SolveInfo> {
        let mut reason = ffi::KSPConvergedReason(0);
        let mut iterations: Index = 0;
        let mut residual = 0.0;
        let mut norm = ffi::KSPNormType_KSP_NORM_DEFAULT;
        // SAFETY: vectors and KSP are valid with matching layouts; outputs are writable.
        unsafe {
            check("KSPSolve", ffi::KSPSolve(self.raw, b.raw, x.raw))?;
            check(
                "KSPGetConvergedReason",
                ffi::KSPGetConvergedReason(self.raw, &mut reason),
            )?;
            check(
                "KSPGetIterationNumber",
                ffi::KSPGetIterationNumber(self.raw, &mut iterations),
            )?;
            check(
                "KSPGetResidualNorm",
                ffi::KSPGetResidualNorm(self.raw, &mut residual),
            )?;
            check("KSPGetNormType", ffi::KSPGetNormType(self.raw, &mut norm))?;
        }
        let reason = reason.0;
        let info = SolveInfo {
            iterations: iterations as usize,
            residual,
            true_residual: self.relative_residual(b, x)?,
            norm: norm_name(norm),
            reason,
            reason_name: reason_name(reason),
        };
        if reason < 0 {
            return Err(NotConverged {
                reason,
                reason_name: info.reason_name,
                iterations: info.iterations,
                residual,
            }
            .into());
        }
        if !info.true_residual.is_finite() {
            return Err(NotConverged {
                reason: DIVERGED_NANORINF,
                reason_name: reason_name(DIVERGED_NANORINF),
                iterations: info.iterations,
                residual: info.true_residual,
            }
            .into());
        }
        Ok(info)
    }

    /// ‖b - A x‖₂ / ‖b‖₂ with the KSP's operator A (collective); for b = 0 the absolute
    /// ‖A x‖₂, so that a non-finite x still shows.
    fn relative_residual(&self, b: &Vector, x: &Vector) -> Result<f64> {
        let mut operator: ffi::Mat = std::ptr::null_mut();
        let mut r: ffi::Vec = std::ptr::null_mut();
        let (mut residual, mut rhs) = (0.0, 0.0);
        // SAFETY: the KSP has operators (a solve just ran); KSPGetOperators lends its
        // reference without taking one. `r` is created here with b's layout and destroyed
        // below whatever happened in between.
        unsafe {
            check(
                "KSPGetOperators",
                ffi::KSPGetOperators(self.raw, &mut operator, std::ptr::null_mut()),
            )?;
            check("VecDuplicate", ffi::VecDuplicate(b.raw, &mut r))?;
            let computed = (|| {
                check("MatMult", ffi::MatMult(operator, x.raw, r))?;
                check("VecAYPX", ffi::VecAYPX(r, -1.0, b.raw))?;
                check(
                    "VecNorm",
                    ffi::VecNorm(r, ffi::NormType::NORM_2, &mut residual),
                )?;
                check(
                    "VecNorm",
                    ffi::VecNorm(b.raw, ffi::NormType::NORM_2, &mut rhs),
                )
            })();
            let destroyed = check("VecDestroy", ffi::VecDestroy(&mut r));
            computed?;
            destroyed?;
        }
        Ok(relative_to(residual, rhs))
    }

    /// The PC type, e.g. "icc", "bjacobi" or "hypre" (set from the options already).
    pub fn pc_type(&self) -> Result<String> {
        // SAFETY: the PC is owned by this valid KSP; it is only read.
        unsafe { pc_type_name(self.configured_pc()?) }
    }

    /// The preconditioner actually in use after set-up, e.g. "icc" or "bjacobi+icc".
    pub fn preconditioner_description(&self) -> Result<String> {
        // SAFETY: the PC and, for block Jacobi, the sub-KSPs are owned by this KSP;
        // type names are static strings owned by PETSc.
        unsafe {
            let pc = self.configured_pc()?;
            let name = pc_type_name(pc)?;
            if name == "bjacobi" || name == "asm" {
                let mut count: Index = 0;
                let mut first: Index = 0;
                let mut subs: *mut ffi::KSP = std::ptr::null_mut();
                let code = if name == "bjacobi" {
                    ffi::PCBJacobiGetSubKSP(pc, &mut count, &mut first, &mut subs)
                } else {
                    ffi::PCASMGetSubKSP(pc, &mut count, &mut first, &mut subs)
                };
                if code == 0 && count > 0 && !subs.is_null() {
                    let mut sub_pc: ffi::PC = std::ptr::null_mut();
                    check("KSPGetPC", ffi::KSPGetPC(*subs, &mut sub_pc))?;
                    return Ok(format!("{name}+{}", pc_type_name(sub_pc)?));
                }
            }
            if name == "hypre" {
                let mut kind: *const std::os::raw::c_char = std::ptr::null();
                if ffi::PCHYPREGetType(pc, &mut kind) == 0 && !kind.is_null() {
                    return Ok(format!("hypre+{}", CStr::from_ptr(kind).to_string_lossy()));
                }
            }
            Ok(name)
        }
    }

    /// Why the preconditioner breaks the symmetry CG relies on, if it does: PETSc's
    /// default restricted additive Schwarz (`-pc_type asm`, `-pc_asm_type restrict`) is
    /// not a symmetric operator, so CG loses its convergence theory and may take more
    /// iterations than no preconditioner at all. Checked for `cg` only; the options are
    /// named under the solver's `prefix`.
    pub fn symmetry_warning(&self, prefix: &str) -> Result<Option<String>> {
        // SAFETY: the KSP is valid; the PC is owned by it; type names are static strings
        // owned by PETSc; PCASMGetType writes one value and is only called on an ASM PC.
        unsafe {
            let mut ksp_type: ffi::KSPType = std::ptr::null();
            check("KSPGetType", ffi::KSPGetType(self.raw, &mut ksp_type))?;
            if ksp_type.is_null() || CStr::from_ptr(ksp_type).to_bytes() != b"cg" {
                return Ok(None);
            }
            if self.pc_type()? != "asm" {
                return Ok(None);
            }
            let pc = self.configured_pc()?;
            let mut asm_type: ffi::PCASMType = ffi::PCASMType_PC_ASM_BASIC;
            check("PCASMGetType", ffi::PCASMGetType(pc, &mut asm_type))?;
            Ok((asm_type != ffi::PCASMType_PC_ASM_BASIC).then(|| {
                format!(
                    "CG with a non-symmetric preconditioner: PETSc's default \
                     -{prefix}pc_asm_type restrict is not symmetric, so CG may need more \
                     iterations than with no preconditioner; add -{prefix}pc_asm_type basic"
                )
            }))
        }
    }
}

/// # Safety
/// `pc` must be a valid PC.
unsafe fn pc_type_name(pc: ffi::PC) -> Result<String> {
    let mut kind: ffi::PCType = std::ptr::null();
    // SAFETY: caller guarantees `pc`; the type name is a static string owned by PETSc.
    check("PCGetType", unsafe { ffi::PCGetType(pc, &mut kind) })?;
    if kind.is_null() {
        return Ok("unset".to_string());
    }
    // SAFETY: non-null, NUL-terminated PETSc string.
    Ok(unsafe { CStr::from_ptr(kind) }
        .to_string_lossy()
        .into_owned())
}

impl Drop for Ksp<'_> {
    fn drop(&mut self) {
        // SAFETY: the guard owns the KSP; destroyed once.
        unsafe {
            ffi::KSPDestroy(&mut self.raw);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::relative_to;

    #[test]
    fn a_relative_residual_keeps_non_finite_values_even_for_a_zero_rhs() {
        assert_eq!(relative_to(1.0, 4.0), 0.25);
        assert_eq!(relative_to(0.0, 0.0), 0.0);
        assert_eq!(relative_to(3.0, 0.0), 3.0);
        assert!(relative_to(f64::NAN, 0.0).is_nan());
        assert!(relative_to(1.0, f64::NAN).is_nan());
        assert!(relative_to(f64::INFINITY, 2.0).is_infinite());
    }
}

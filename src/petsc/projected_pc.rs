//! A preconditioner that is handed only constant-free residuals: a PCSHELL that removes
//! the mean of its input, then applies the PC the KSP was configured with.
//!
//! With the constant null space attached to the operator, KSP removes the constant from
//! each preconditioned residual z = B r (`KSP_RemoveNullSpace`, PETSc 3.18), but not from
//! r before B sees it. Rounding in the products with A leaves a constant part in CG's
//! residual that does not fall as the residual does; a preconditioner built from a
//! matrix close to the singular A (the pinned Laplacian's lowest mode is nearly
//! constant) can map it to a large non-constant vector, which the projection after B
//! keeps. Removing it before B as well makes CG's preconditioner P B P (P = I - 11ᵀ/n):
//! symmetric, and positive definite on the constant-free vectors when B is, whatever B
//! does to a constant.
use super::error::{check, Result};
use super::ffi;
use std::os::raw::c_void;

/// The shell's context: the configured PC (one reference held) and the buffer its input
/// is projected into (made at the first application, with the input's layout).
struct Projection {
    inner: ffi::PC,
    work: ffi::Vec,
}

/// Replaces the PC of `ksp` by a shell that projects, then applies that PC, which keeps
/// its type, options and prefix and is built in the shell's set-up from the operators
/// handed to the KSP. Returns the configured PC, owned by the shell from now on (valid as
/// long as the KSP).
///
/// # Safety
/// `ksp` must be a valid KSP whose PC has been configured (KSPSetFromOptions) and that
/// has no operators yet.
pub(super) unsafe fn project_before(ksp: ffi::KSP) -> Result<ffi::PC> {
    let mut inner: ffi::PC = std::ptr::null_mut();
    let mut comm: ffi::MPI_Comm = std::ptr::null_mut();
    let mut shell: ffi::PC = std::ptr::null_mut();
    // SAFETY: `ksp` is valid (caller). The configured PC gets one more reference, which the
    // context owns, so KSPSetPC's release of the KSP's own leaves it alive. Until the
    // destroy hook is set, the context and its reference are released here on failure;
    // from then on the shell releases them when it is destroyed.
    unsafe {
        check("KSPGetPC", ffi::KSPGetPC(ksp, &mut inner))?;
        check(
            "PetscObjectGetComm",
            ffi::PetscObjectGetComm(ksp as ffi::PetscObject, &mut comm),
        )?;
        check("PCCreate", ffi::PCCreate(comm, &mut shell))?;
        let configured = (|| {
            check("PCSetType", ffi::PCSetType(shell, c"shell".as_ptr()))?;
            check(
                "PCShellSetName",
                ffi::PCShellSetName(shell, c"the mean removed from the residual, then".as_ptr()),
            )?;
            check(
                "PetscObjectReference",
                ffi::PetscObjectReference(inner as ffi::PetscObject),
            )
        })();
        if let Err(error) = configured {
            ffi::PCDestroy(&mut shell);
            return Err(error);
        }
        let context = Box::into_raw(Box::new(Projection {
            inner,
            work: std::ptr::null_mut(),
        }));
        let hooked = check(
            "PCShellSetContext",
            ffi::PCShellSetContext(shell, context as *mut c_void),
        )
        .and_then(|()| {
            check(
                "PCShellSetDestroy",
                ffi::PCShellSetDestroy(shell, Some(destroy)),
            )
        });
        if let Err(error) = hooked {
            ffi::PCDestroy(&mut shell);
            let mut context = Box::from_raw(context);
            ffi::PCDestroy(&mut context.inner);
            return Err(error);
        }
        let installed = (|| {
            check("PCShellSetApply", ffi::PCShellSetApply(shell, Some(apply)))?;
            check("PCShellSetSetUp", ffi::PCShellSetSetUp(shell, Some(set_up)))?;
            check("PCShellSetView", ffi::PCShellSetView(shell, Some(view)))?;
            check("KSPSetPC", ffi::KSPSetPC(ksp, shell))
        })();
        // The KSP holds the shell now (or nothing did, and this destroys it with its
        // context).
        let released = check("PCDestroy", ffi::PCDestroy(&mut shell));
        installed?;
        released?;
    }
    Ok(inner)
}

/// The shell's context.
///
/// # Safety
/// `pc` is a shell made by [`project_before`].
unsafe fn projection<'a>(pc: ffi::PC) -> std::result::Result<&'a mut Projection, i32> {
    let mut context: *mut c_void = std::ptr::null_mut();
    // SAFETY: PCShellGetContext writes the pointer set in `project_before`, a live
    // `Projection` until the shell's destroy hook runs (PETSc calls one hook at a time).
    unsafe {
        let code = ffi::PCShellGetContext(pc, &mut context as *mut *mut c_void as *mut c_void);
        if code != 0 {
            return Err(code);
        }
        Ok(&mut *(context as *mut Projection))
    }
}

/// Passes the inner PC's failure, if any, on to the shell, where KSP looks for it.
///
/// # Safety
/// Both are valid PCs.
unsafe fn pass_failure_on(inner: ffi::PC, shell: ffi::PC) -> std::result::Result<(), i32> {
    let code = |code: ffi::PetscErrorCode| if code == 0 { Ok(()) } else { Err(code) };
    let mut reason = ffi::PCFailedReason_PC_NOERROR;
    // SAFETY: both PCs are valid (caller); one value is read and written.
    unsafe {
        code(ffi::PCGetFailedReason(inner, &mut reason))?;
        if reason != ffi::PCFailedReason_PC_NOERROR {
            code(ffi::PCSetFailedReason(shell, reason))?;
        }
    }
    Ok(())
}

/// PCShell apply hook: y = B (x - mean(x)).
unsafe extern "C" fn apply(pc: ffi::PC, x: ffi::Vec, y: ffi::Vec) -> ffi::PetscErrorCode {
    let code = |code: ffi::PetscErrorCode| if code == 0 { Ok(()) } else { Err(code) };
    // SAFETY: PETSc calls this with the shell and two valid vectors of the operator's
    // layout; the buffer is made with x's layout, and KSP keeps the layout (a new KSP is
    // made when it changes).
    let applied = || unsafe {
        let projection = projection(pc)?;
        if projection.work.is_null() {
            code(ffi::VecDuplicate(x, &mut projection.work))?;
        }
        let (mut sum, mut size) = (0.0, 0 as ffi::PetscInt);
        code(ffi::VecCopy(x, projection.work))?;
        code(ffi::VecSum(projection.work, &mut sum))?;
        code(ffi::VecGetSize(projection.work, &mut size))?;
        code(ffi::VecShift(projection.work, -sum / size as f64))?;
        code(ffi::PCApply(projection.inner, projection.work, y))?;
        pass_failure_on(projection.inner, pc)
    };
    applied().err().unwrap_or(0)
}

/// PCShell set-up hook: builds the configured PC from the shell's operators.
unsafe extern "C" fn set_up(pc: ffi::PC) -> ffi::PetscErrorCode {
    let code = |code: ffi::PetscErrorCode| if code == 0 { Ok(()) } else { Err(code) };
    // SAFETY: PETSc calls this with the shell, whose operators were set by
    // KSPSetOperators; PCGetOperators lends them, PCSetOperators takes its own references.
    let built = || unsafe {
        let projection = projection(pc)?;
        let (mut operator, mut preconditioning): (ffi::Mat, ffi::Mat) =
            (std::ptr::null_mut(), std::ptr::null_mut());
        code(ffi::PCGetOperators(pc, &mut operator, &mut preconditioning))?;
        code(ffi::PCSetOperators(
            projection.inner,
            operator,
            preconditioning,
        ))?;
        code(ffi::PCSetUp(projection.inner))?;
        pass_failure_on(projection.inner, pc)
    };
    built().err().unwrap_or(0)
}

/// PCShell view hook (`-ksp_view`): the configured PC.
unsafe extern "C" fn view(pc: ffi::PC, viewer: ffi::PetscViewer) -> ffi::PetscErrorCode {
    // SAFETY: PETSc calls this with the shell and a valid viewer.
    unsafe {
        match projection(pc) {
            Ok(projection) => ffi::PCView(projection.inner, viewer),
            Err(code) => code,
        }
    }
}

/// PCShell destroy hook: releases the configured PC and the buffer, then the context.
unsafe extern "C" fn destroy(pc: ffi::PC) -> ffi::PetscErrorCode {
    // SAFETY: PETSc calls this once, when the shell is destroyed; the context is the
    // `Box::into_raw` of `project_before` and is not used after this.
    unsafe {
        let projection = match projection(pc) {
            Ok(projection) => Box::from_raw(projection as *mut Projection),
            Err(code) => return code,
        };
        let Projection {
            mut inner,
            mut work,
        } = *projection;
        let mut code = 0;
        if !work.is_null() {
            code = ffi::VecDestroy(&mut work);
        }
        let destroyed = ffi::PCDestroy(&mut inner);
        if code == 0 {
            code = destroyed;
        }
        code
    }
}

//! Distributed PETSc vectors (`VecMPI`).
use super::error::{check, Result};
use super::{ffi, Index};
use std::marker::PhantomData;

/// An MPI vector whose local part is one entry per particle owned by this rank; it
/// lives no longer than the [`super::Comm`] it was created on.
pub struct Vector<'a> {
    pub(crate) raw: ffi::Vec,
    alive: PhantomData<super::Comm<'a>>,
}

impl<'a> Vector<'a> {
    /// Creates a vector with `local` entries here and `global` in all (collective).
    pub fn new(comm: super::Comm<'a>, local: usize, global: usize) -> Result<Vector<'a>> {
        let mut raw: ffi::Vec = std::ptr::null_mut();
        // SAFETY: `raw` receives a new vector owned by the returned guard.
        let code =
            unsafe { ffi::VecCreateMPI(comm.raw(), local as Index, global as Index, &mut raw) };
        check("VecCreateMPI", code)?;
        Ok(Vector {
            raw,
            alive: PhantomData,
        })
    }

    /// Number of entries stored on this rank.
    pub fn local_len(&self) -> Result<usize> {
        let mut n: Index = 0;
        // SAFETY: `self.raw` is a valid vector; `n` is writable.
        check("VecGetLocalSize", unsafe {
            ffi::VecGetLocalSize(self.raw, &mut n)
        })?;
        Ok(n as usize)
    }

    /// Runs `f` on the local entries, writable (VecGetArray / VecRestoreArray).
    pub fn with_local_mut<R>(&mut self, f: impl FnOnce(&mut [f64]) -> R) -> Result<R> {
        let len = self.local_len()?;
        let mut data: *mut f64 = std::ptr::null_mut();
        // SAFETY: `self.raw` is valid; PETSc returns a pointer to `len` contiguous scalars.
        check("VecGetArray", unsafe {
            ffi::VecGetArray(self.raw, &mut data)
        })?;
        let slice: &mut [f64] = if len == 0 {
            &mut []
        } else {
            // SAFETY: the array is valid for `len` entries until VecRestoreArray below and
            // we hold `&mut self`, so nothing else reaches it meanwhile.
            unsafe { std::slice::from_raw_parts_mut(data, len) }
        };
        let result = f(slice);
        // SAFETY: returns the array obtained above.
        check("VecRestoreArray", unsafe {
            ffi::VecRestoreArray(self.raw, &mut data)
        })?;
        Ok(result)
    }

    /// Copies `values` (one per local entry) into the vector.
    pub fn set_local(&mut self, values: &[f64]) -> Result<()> {
        let len = self.local_len()?;
        if len != values.len() {
            return Err(super::PetscError::Invalid(format!(
                "{} values for a vector with {len} local entries",
                values.len()
            )));
        }
        self.with_local_mut(|local| local.copy_from_slice(values))
    }

    /// Copies the local entries out.
    pub fn to_local_vec(&mut self) -> Result<Vec<f64>> {
        self.with_local_mut(|local| local.to_vec())
    }
}

impl Drop for Vector<'_> {
    fn drop(&mut self) {
        // SAFETY: the guard owns the vector; destroyed once.
        unsafe {
            ffi::VecDestroy(&mut self.raw);
        }
    }
}

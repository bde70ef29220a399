//! Generates raw PETSc bindings from `petscksp.h`, located through `pkg-config PETSc`.
use std::{env, path::PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=src/petsc/wrapper.h");
    let petsc = pkg_config::Config::new()
        .atleast_version("3.18")
        .probe("PETSc")
        .expect("PETSc not found by pkg-config: install petsc-dev (scripts/setup does)");
    let mpi_include = pkg_config::probe_library("ompi-c")
        .map(|lib| lib.include_paths)
        .unwrap_or_default();
    let mut builder = bindgen::Builder::default()
        .header("src/petsc/wrapper.h")
        .allowlist_function("(Petsc|Mat|Vec|KSP|PC|MatNullSpace|IS)[A-Za-z]*")
        .allowlist_var("PETSC_.*")
        .allowlist_type("(Petsc|Mat|Vec|KSP|PC|InsertMode|NormType)[A-Za-z_]*")
        .rustified_enum("(InsertMode|MatAssemblyType|MatOption|NormType|PetscBool)")
        // Values PETSc writes back are kept as newtypes: an unknown value is never UB.
        .newtype_enum("KSPConvergedReason")
        .derive_default(true)
        .layout_tests(false)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()));
    for path in petsc.include_paths.iter().chain(mpi_include.iter()) {
        builder = builder.clang_arg(format!("-I{}", path.display()));
    }
    let bindings = builder.generate().expect("bindgen failed on petscksp.h");
    let out = PathBuf::from(env::var("OUT_DIR").unwrap()).join("petsc_bindings.rs");
    bindings
        .write_to_file(out)
        .expect("cannot write PETSc bindings");
}

//! The crate's tests link libtorch (models) and libpython (generator, whose flags the study
//! writes): rpaths to the venv's copies, passed on by those crates' build scripts (`links`).
fn main() {
    for var in ["DEP_HGBENCH_PYTHON_LIBDIR", "DEP_HGBENCH_TORCH_LIBDIR"] {
        println!("cargo:rerun-if-env-changed={var}");
        if let Ok(dir) = std::env::var(var) {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
    }
}

//! The binary embeds libpython (generator) and links libtorch (models): give it rpaths to the
//! venv's copies so it runs without LD_LIBRARY_PATH. The folders come from those crates' build
//! scripts (`links`).
fn main() {
    for var in ["DEP_HGBENCH_PYTHON_LIBDIR", "DEP_HGBENCH_TORCH_LIBDIR"] {
        println!("cargo:rerun-if-env-changed={var}");
        if let Ok(dir) = std::env::var(var) {
            // All of the package's link targets: the binary and its integration tests.
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
    }
}

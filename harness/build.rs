//! The generator embeds libpython; give the binary an rpath to the venv's copy so it runs
//! without LD_LIBRARY_PATH. The directory comes from the generator's build script (`links`).
fn main() {
    if let Ok(dir) = std::env::var("DEP_HGBENCH_PYTHON_LIBDIR") {
        // All of the package's link targets: the binary and its integration tests.
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}

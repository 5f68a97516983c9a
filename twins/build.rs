//! The crate's tests link libtorch (through models): an rpath to the venv torch's lib folder,
//! which the models crate passes on (`links`), so they run without LD_LIBRARY_PATH.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_HGBENCH_TORCH_LIBDIR");
    if let Ok(dir) = std::env::var("DEP_HGBENCH_TORCH_LIBDIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}

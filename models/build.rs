//! libtorch must be found at run time without LD_LIBRARY_PATH: torch-sys reports the venv
//! torch's lib folder (DEP_TCH_LIBTORCH_LIB); give this crate's tests an rpath to it and pass
//! the folder on (`links`) so the harness binary gets the same rpath.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(lib) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
        println!("cargo:libdir={lib}");
    }
}

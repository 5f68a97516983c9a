//! Finds the project venv's Python at build time so the binary loads the same libpython at run
//! time (rpath), starts it from that Python's home (not the PATH's) and can put the venv's
//! site-packages on the embedded interpreter's path.
use std::process::Command;

fn main() {
    let config = pyo3_build_config::get();
    let lib_dir = config
        .lib_dir()
        .map(str::to_string)
        .expect("pyo3 found no libpython directory: run `make setup`");
    // Applies to this crate's tests; dependents (the harness) read it back through `links`.
    println!("cargo:rustc-link-arg=-Wl,-rpath,{lib_dir}");
    println!("cargo:libdir={lib_dir}");

    let python = config
        .executable()
        .map(str::to_string)
        .expect("pyo3 found no Python executable: run `make setup`");
    let out = Command::new(&python)
        .args([
            "-c",
            "import site, sys; print(site.getsitepackages()[0]); print(sys.base_prefix); \
             print(f'python{sys.version_info[0]}.{sys.version_info[1]}')",
        ])
        .output()
        .expect("cannot run the venv's python");
    let text = String::from_utf8(out.stdout).expect("utf-8 paths");
    let mut lines = text.lines();
    let site = lines.next().expect("site-packages path");
    let home = lines.next().expect("base prefix");
    let lib = lines.next().expect("pythonX.Y");
    println!("cargo:rustc-env=HGBENCH_BUILD_PYTHON_HOME={home}");
    println!("cargo:rustc-env=HGBENCH_BUILD_PYTHON_LIB={lib}");
    println!("cargo:rustc-env=HGBENCH_BUILD_SITE_PACKAGES={site}");
    println!("cargo:rustc-env=HGBENCH_BUILD_PYTHON={python}");
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-changed=build.rs");
}

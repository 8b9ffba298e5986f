//! Lets `cargo run` and `cargo test` find MuJoCo's shared library without
//! LD_LIBRARY_PATH: the binaries carry an rpath to the folder that
//! `scripts/setup.sh` fills (set in `.cargo/config.toml`).
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    match std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(dir) => {
            if !std::path::Path::new(&dir).join("libmujoco.so").exists() {
                println!(
                    "cargo::error=MuJoCo not found in {dir}: run scripts/setup.sh first"
                );
            }
            println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
        }
        Err(_) => println!(
            "cargo::warning=MUJOCO_DYNAMIC_LINK_DIR is not set; binaries need LD_LIBRARY_PATH to find libmujoco.so"
        ),
    }
}

//! Build script of the Teensy 4.0 binaries: links them with the memory map that `teensy4-bsp`
//! (through `imxrt-rt`) generates as `t4link.x` (FlexSPI boot header, ITCM code, DTCM data
//! and stack; the layout is the BSP's, see the README). Host builds get nothing, so the host
//! stubs of the binaries link as ordinary host programs.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=TARGET");
    if std::env::var("TARGET").as_deref() == Ok("thumbv7em-none-eabihf") {
        println!("cargo:rustc-link-arg-bins=-Tt4link.x");
    }
}

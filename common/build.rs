//! Gives the wire format an identity: a hash of `src/wire.rs`, the module that defines every
//! message between processes. Processes built from different message definitions refuse each
//! other's messages ("built from wire schema X but the run uses Y") instead of misreading them.

fn main() {
    println!("cargo:rerun-if-changed=src/wire.rs");
    let text = std::fs::read("src/wire.rs").expect("src/wire.rs is readable");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text {
        h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    println!("cargo:rustc-env=IMAGINE_WIRE_SCHEMA={h:016x}");
}

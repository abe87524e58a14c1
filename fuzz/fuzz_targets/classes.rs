//! libFuzzer target: [`bodies::classes`] on arbitrary bytes.
#![no_main]

#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    bodies::classes(data);
});

//! libFuzzer target: [`bodies::cifar_archive`] on arbitrary bytes.
#![no_main]

#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    bodies::cifar_archive(data);
});

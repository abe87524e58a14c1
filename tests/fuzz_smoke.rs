//! A quick, seeded stand-in for the fuzz targets of `fuzz/` that runs in `cargo test`: every
//! target's body (`fuzz/bodies.rs`) on a few thousand random mutations of its valid seeds.
//! A panic in a reader fails the test and names the target, the iteration and the input.

#[path = "../fuzz/bodies.rs"]
mod bodies;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Mutations per target; all six targets together take well under a second in release.
const ITERATIONS: usize = 3000;

/// Values that stress header fields (sizes, counts, lengths) when written over them.
const INTERESTING_U32: [u32; 8] = [0, 1, 2, 0x7f, 0xff, 0x8000_0000, u32::MAX - 1, u32::MAX];

/// Numbers that stress a config's ranges when written over one of its numbers.
const INTERESTING_NUMBERS: [&str; 10] = [
    "0",
    "-1",
    "1",
    "0.5",
    "1e308",
    "-1e-308",
    "nan",
    "inf",
    "9223372036854775807",
    "99999999999",
];

/// One random edit of `input`: bit flips, byte and word overwrites, insertions, deletions,
/// duplications, truncation, a splice from `other`, or (text) a number replaced.
fn mutate_once(input: &mut Vec<u8>, other: &[u8], rng: &mut ChaCha8Rng) {
    let len = input.len();
    let pos = |rng: &mut ChaCha8Rng| rng.random_range(0..=len);
    match rng.random_range(0..9) {
        0 if len > 0 => {
            let i = rng.random_range(0..len);
            input[i] ^= 1 << rng.random_range(0..8);
        }
        1 if len > 0 => {
            let i = rng.random_range(0..len);
            input[i] = [0, 1, 0x7f, 0x80, 0xff][rng.random_range(0..5)];
        }
        2 if len >= 4 => {
            let i = rng.random_range(0..=len - 4);
            let v = INTERESTING_U32[rng.random_range(0..INTERESTING_U32.len())];
            let bytes = if rng.random() {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            };
            input[i..i + 4].copy_from_slice(&bytes);
        }
        3 => {
            let at = pos(rng);
            let n = rng.random_range(1..=8);
            let junk: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            input.splice(at..at, junk);
        }
        4 if len > 0 => {
            let a = rng.random_range(0..len);
            let b = (a + rng.random_range(1..=16)).min(len);
            input.drain(a..b);
        }
        5 if len > 0 => {
            let a = rng.random_range(0..len);
            let b = (a + rng.random_range(1..=32)).min(len);
            let piece = input[a..b].to_vec();
            let at = pos(rng);
            input.splice(at..at, piece);
        }
        6 => input.truncate(pos(rng)),
        7 if !other.is_empty() => {
            let a = rng.random_range(0..other.len());
            let b = (a + rng.random_range(1..=64)).min(other.len());
            let at = pos(rng);
            input.splice(at..at, other[a..b].iter().copied());
        }
        _ => replace_number(input, rng),
    }
}

/// Replaces the digits at a random number of a text with an interesting number.
fn replace_number(input: &mut Vec<u8>, rng: &mut ChaCha8Rng) {
    let starts: Vec<usize> = (0..input.len())
        .filter(|&i| input[i].is_ascii_digit() && (i == 0 || !input[i - 1].is_ascii_digit()))
        .collect();
    if starts.is_empty() {
        return;
    }
    let a = starts[rng.random_range(0..starts.len())];
    let b = (a..input.len())
        .find(|&i| !(input[i].is_ascii_digit() || input[i] == b'.'))
        .unwrap_or(input.len());
    let by = INTERESTING_NUMBERS[rng.random_range(0..INTERESTING_NUMBERS.len())];
    input.splice(a..b, by.bytes());
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn seeds_are_accepted_by_their_readers() {
    let seeds = bodies::seeds();
    for (target, body) in bodies::TARGETS {
        let mine: Vec<_> = seeds.iter().filter(|s| s.0 == target).collect();
        assert!(!mine.is_empty(), "{target} has no seed");
        for (_, name, bytes) in mine {
            assert!(body(bytes), "{target}: seed {name} is refused");
        }
    }
}

#[test]
fn readers_survive_seeded_mutations() {
    let seeds = bodies::seeds();
    for (t, (target, body)) in bodies::TARGETS.into_iter().enumerate() {
        let mine: Vec<&Vec<u8>> = seeds
            .iter()
            .filter(|s| s.0 == target)
            .map(|s| &s.2)
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(0xf022 + t as u64);
        let mut accepted = 0;
        for i in 0..ITERATIONS {
            let mut input = mine[i % mine.len()].clone();
            let other = mine[rng.random_range(0..mine.len())];
            for _ in 0..rng.random_range(1..=4) {
                mutate_once(&mut input, other, &mut rng);
            }
            match std::panic::catch_unwind(|| body(&input)) {
                Ok(ok) => accepted += usize::from(ok),
                Err(_) => panic!("{target}: iteration {i} panicked on input {}", hex(&input)),
            }
        }
        // Some mutations are harmless (a changed weight, a comment): the run reaches the
        // readers' accepting paths, not only their first check.
        assert!(accepted > 0, "{target}: no mutation was accepted");
        eprintln!("{target}: {ITERATIONS} mutations, {accepted} accepted");
    }
}

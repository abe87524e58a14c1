//! The machine's limits as `train` measures them ([`bidirnet::kernels::limits`]): the f32 FMA
//! peak and the triad bandwidth on the rayon pool's threads, printed as JSON, `runs` times.
//!
//! ```sh
//! cargo run --release --example limits -- 5            # RAYON_NUM_THREADS=1 for one thread
//! ```

fn main() {
    let runs: usize = std::env::args()
        .nth(1)
        .map_or(1, |a| a.parse().expect("runs: a count"));
    for _ in 0..runs {
        let clock = std::time::Instant::now();
        let limits = bidirnet::kernels::limits::measure();
        let mut json = serde_json::to_value(&limits).expect("limits as JSON");
        json["measure_seconds"] = clock.elapsed().as_secs_f64().into();
        println!("{json}");
    }
}

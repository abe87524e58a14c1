//! The clean drawings of Figures 5 and 6: non-empty, inside their canvas or box, and
//! pairwise distinct; jittered drawings stay in their box.

use synth::{clean_pattern, grid_box, render_pattern, Canvas, JitterConfig, Rect, Shape};

fn white(c: &Canvas) -> usize {
    c.pixels.iter().filter(|&&v| v > 0.5).count()
}

fn l1(a: &Canvas, b: &Canvas) -> f32 {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .map(|(x, y)| (x - y).abs())
        .sum()
}

/// Whether every white pixel of `c` lies in `r`.
fn white_inside(c: &Canvas, r: Rect) -> bool {
    (0..c.height).all(|y| (0..c.width).all(|x| c.get(x, y) == 0.0 || r.contains(x, y)))
}

#[test]
fn names_and_indices_follow_figure_5() {
    let names: Vec<_> = Shape::ALL.iter().map(|s| s.name()).collect();
    assert_eq!(
        names,
        [
            "hourglass",
            "vertical_slabs",
            "triangle",
            "trapezoid",
            "pentagon",
            "horizontal_slabs",
            "square",
            "circle",
            "star"
        ]
    );
    for (k, s) in Shape::ALL.iter().enumerate() {
        assert_eq!(s.index(), k);
        assert_eq!(Shape::from_index(k), Some(*s));
    }
    assert_eq!(Shape::from_index(9), None);
}

#[test]
fn clean_shapes_are_binary_nonempty_and_clear_of_the_border() {
    for s in Shape::ALL {
        let c = s.clean(50);
        assert!(c.pixels.iter().all(|&v| v == 0.0 || v == 1.0));
        // The smallest shape (the star) covers 700 of 2500 pixels; 10 % is a floor well
        // below every shape and far above a degenerate drawing.
        assert!(
            white(&c) > 250,
            "{} has {} white pixels",
            s.name(),
            white(&c)
        );
        // Extents stay within ±0.95 of the unit frame, so the outermost pixel ring is black:
        // nothing was clipped by the canvas edge.
        let inner = Rect::new(1, 1, 48, 48);
        assert!(white_inside(&c, inner), "{} touches the border", s.name());
    }
}

#[test]
fn clean_shapes_are_pairwise_distinct() {
    let cs: Vec<Canvas> = Shape::ALL.iter().map(|s| s.clean(50)).collect();
    for i in 0..9 {
        for j in i + 1..9 {
            // The closest pair measured is square vs circle at 268 differing pixels (10.7 %
            // of 2500); 150 (6 %) leaves room for small geometry changes but rejects lookalikes.
            let d = l1(&cs[i], &cs[j]);
            assert!(d > 150.0, "{i} vs {j}: L1 {d}");
        }
    }
}

#[test]
fn shapes_in_a_16_px_box_stay_nonempty_and_distinct() {
    // Box 0 of a 50-px canvas is 16 × 16 (edges at floor(50 i / 3)).
    let b = grid_box(50, 0);
    assert_eq!((b.w, b.h), (16, 16));
    let cs: Vec<Canvas> = Shape::ALL
        .iter()
        .map(|s| {
            let mut c = Canvas::black(50, 50);
            s.render(&mut c, b, &synth::Transform::IDENTITY);
            c
        })
        .collect();
    for (s, c) in Shape::ALL.iter().zip(&cs) {
        // The star, smallest, covers 76 of the 256 box pixels; 25 (≈ 10 %) is a floor.
        assert!(white(c) > 25, "{}: {} px", s.name(), white(c));
    }
    for i in 0..9 {
        for j in i + 1..9 {
            // Measured minimum: 24 differing pixels (square vs circle) out of 256; 12 (≈ 5 %)
            // still means visibly different drawings.
            let d = l1(&cs[i], &cs[j]);
            assert!(
                d >= 12.0,
                "{} vs {}: L1 {d}",
                Shape::ALL[i].name(),
                Shape::ALL[j].name()
            );
        }
    }
}

#[test]
fn grid_boxes_tile_the_canvas() {
    for size in [50, 9, 64] {
        let mut count = vec![0u8; (size * size) as usize];
        for k in 0..9 {
            let r = grid_box(size, k);
            for y in r.y..r.y + r.h {
                for x in r.x..r.x + r.w {
                    count[(y * size + x) as usize] += 1;
                }
            }
        }
        assert!(count.iter().all(|&c| c == 1), "size {size}");
    }
    // Row-major from the top left: box 2 is top right, box 6 bottom left.
    assert_eq!(grid_box(50, 2), Rect::new(33, 0, 17, 16));
    assert_eq!(grid_box(50, 6), Rect::new(0, 33, 16, 17));
}

#[test]
fn clean_patterns_lie_in_their_box_and_are_distinct() {
    let ps: Vec<Canvas> = (0..9).map(|k| clean_pattern(50, k)).collect();
    for (k, p) in ps.iter().enumerate() {
        assert!(white(p) > 25, "pattern {k} nearly empty");
        assert!(
            white_inside(p, grid_box(50, k)),
            "pattern {k} leaves box {k}"
        );
    }
    for i in 0..9 {
        for j in i + 1..9 {
            // Patterns occupy disjoint boxes, so L1 is the sum of two areas; the two smallest
            // (star 76 + triangle 91) give 167. 100 is a floor below that.
            assert!(l1(&ps[i], &ps[j]) > 100.0, "patterns {i} and {j}");
        }
    }
}

#[test]
fn jittered_patterns_never_leave_their_box() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    // A generous jitter: the renderer clips to the box, whatever the transform.
    let jit = JitterConfig {
        max_shift: 0.3,
        max_scale: 0.5,
        max_rotation_deg: 45.0,
    };
    for _ in 0..20 {
        for k in 0..9 {
            let p = render_pattern(50, k, &jit.sample(&mut rng));
            assert!(white_inside(&p, grid_box(50, k)), "pattern {k}");
        }
    }
}

#[test]
fn zero_jitter_gives_the_clean_drawing() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let t = JitterConfig::none().sample(&mut rng);
    assert_eq!(t, synth::Transform::IDENTITY);
}

use bidirnet::localize::*;
use bidirnet::model_io::Model;
use ndarray::Axis;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = Path::new(&args[1]);
    let model = Model::<f32>::load(&dir.join("detector_model")).unwrap();
    let sd = dir.join("scenes");
    let index = synth::read_scenes_json(&sd.join("scenes.json")).unwrap();
    let generated: Option<Vec<synth::Scene>> = args.get(5).map(|v| {
        let cfg = synth::SceneConfig {
            variation: v.parse().unwrap(),
            ..Default::default()
        };
        synth::generate_scenes_seeded(&cfg, 60, 4242).unwrap()
    });
    let list: Vec<(image::GrayImage, Vec<synth::SceneObject>)> = match generated {
        Some(g) => g.into_iter().map(|s| (s.image, s.objects)).collect(),
        None => index
            .scenes
            .iter()
            .map(|e| {
                (
                    image::open(sd.join(&e.file)).unwrap().to_luma8(),
                    e.objects.clone(),
                )
            })
            .collect(),
    };
    let bg = model.class_names.len() - 1;
    let office = Model::<f32>::load(&dir.join("model")).unwrap();
    let oside = (office.network.input_size() as f64).sqrt().round() as usize;
    let mut fstats = [0usize; 8];
    let side = (model.network.input_size() as f64).sqrt().round() as usize;
    let minb: f64 = args.get(2).map_or(0.2, |v| v.parse().unwrap());
    let maxb: f64 = args.get(3).map_or(0.9, |v| v.parse().unwrap());
    let thr: f32 = args.get(4).map_or(0.9, |v| v.parse().unwrap());
    let cfg = LocalizerConfig {
        min_block: minb,
        max_block: maxb,
        ..Default::default()
    };
    let n = 2000;
    let mut stats = vec![0usize; 8];
    let mut total = 0;
    let mut hist = [0usize; 11];
    let mut scales: Vec<f64> = Vec::new();
    let mut argmax_right = 0;
    for (s, (img, objects)) in list.iter().enumerate() {
        let (w, h) = img.dimensions();
        for (o, obj) in objects.iter().enumerate() {
            total += 1;
            let t = obj.label;
            let truth = BlockBox {
                x: obj.x,
                y: obj.y,
                w: obj.w,
                h: obj.h,
            };
            let mut rng = ChaCha8Rng::seed_from_u64((s * 10 + o) as u64);
            let blocks = random_blocks(w, h, &cfg, n, &mut rng).unwrap();
            let x = extract_blocks::<f32>(img, &blocks, side, Resample::Area).unwrap();
            let p = model.network.predict_proba(x.view());
            let xt = extract_blocks::<f32>(img, &[truth], side, Resample::Area).unwrap();
            let pt = model.network.predict_proba(xt.view());
            let am = pt
                .row(0)
                .iter()
                .enumerate()
                .fold((0, -1.0f32), |a, (c, &v)| if v > a.1 { (c, v) } else { a })
                .0;
            if am == t {
                argmax_right += 1;
            }
            let pts: Vec<f32> = p.axis_iter(Axis(0)).map(|r| r[t]).collect();
            let ious: Vec<f64> = blocks.iter().map(|b| b.iou(&truth)).collect();
            // A: first hit >= 0.9
            let first = pts.iter().position(|&v| v >= thr);
            if first.is_some_and(|i| ious[i] >= 0.5) {
                stats[0] += 1;
            }
            if let Some(i) = first {
                let b = ((ious[i] * 10.0) as usize).min(9);
                hist[b] += 1;
                let sc = blocks[i].w as f64 / truth.w as f64;
                if ious[i] < 0.5 && ious[i] > 0.0 {
                    scales.push(sc);
                }
            } else {
                hist[10] += 1;
            }
            // B: argmax over all blocks
            let best = (0..n).max_by(|&a, &b| pts[a].total_cmp(&pts[b])).unwrap();
            if ious[best] >= 0.5 {
                stats[1] += 1;
            }
            // any block with iou>=.5 and p>=.9
            if (0..n).any(|i| ious[i] >= 0.5 && pts[i] >= thr) {
                stats[2] += 1;
            }
            // how many blocks with iou>=0.5 at all
            if (0..n).any(|i| ious[i] >= 0.5) {
                stats[3] += 1;
            }
            // C: weighted consensus: sum of p over blocks overlapping (iou>.3) each candidate; pick max
            let score: Vec<f64> = (0..n)
                .map(|i| {
                    if pts[i] < 0.5 {
                        return 0.0;
                    }
                    (0..n)
                        .filter(|&j| pts[j] >= 0.5 && blocks[i].iou(&blocks[j]) > 0.5)
                        .map(|j| pts[j] as f64)
                        .sum()
                })
                .collect();
            let bc = (0..n)
                .max_by(|&a, &b| score[a].total_cmp(&score[b]))
                .unwrap();
            if ious[bc] >= 0.5 {
                stats[4] += 1;
            }
            // D: first hit, then refine by local random search maximizing p(target)
            if let Some(i0) = first {
                let mut cur = blocks[i0];
                let mut curp = pts[i0];
                for round in 0..4 {
                    let spread = 0.25 / (1 << round) as f64 * 2.0;
                    let cands: Vec<BlockBox> = (0..32)
                        .map(|_| {
                            let sc = 1.0 + rng.random_range(-spread..=spread) * 0.8;
                            let side = ((cur.w as f64) * sc).round().clamp(8.0, w.min(h) as f64);
                            let cx = cur.x as f64
                                + cur.w as f64 / 2.0
                                + cur.w as f64 * rng.random_range(-spread..=spread) * 0.5;
                            let cy = cur.y as f64
                                + cur.w as f64 / 2.0
                                + cur.w as f64 * rng.random_range(-spread..=spread) * 0.5;
                            let x = (cx - side / 2.0).round().clamp(0.0, w as f64 - side);
                            let y = (cy - side / 2.0).round().clamp(0.0, h as f64 - side);
                            BlockBox {
                                x: x as u32,
                                y: y as u32,
                                w: side as u32,
                                h: side as u32,
                            }
                        })
                        .collect();
                    let xc = extract_blocks::<f32>(img, &cands, side, Resample::Area).unwrap();
                    let pc = model.network.predict_proba(xc.view());
                    for (k, b) in cands.iter().enumerate() {
                        if pc[[k, t]] > curp {
                            curp = pc[[k, t]];
                            cur = *b;
                        }
                    }
                }
                if cur.iou(&truth) >= 0.5 {
                    stats[5] += 1;
                }
            }
            let _ = bg;
            let xo = extract_blocks::<f32>(img, &blocks, oside, Resample::Area).unwrap();
            let po = office.network.predict_proba(xo.view());
            let pot: Vec<f32> = po.axis_iter(Axis(0)).map(|r| r[t]).collect();
            let oam: Vec<bool> = po
                .axis_iter(Axis(0))
                .map(|r| {
                    r.iter()
                        .enumerate()
                        .fold((0, -1.0f32), |a, (c, &v)| if v > a.1 { (c, v) } else { a })
                        .0
                        == t
                })
                .collect();
            // F: det >= thr and office argmax == t
            let f = (0..n).find(|&i| pts[i] >= thr && oam[i]);
            if f.is_some_and(|i| ious[i] >= 0.5) {
                fstats[0] += 1;
            }
            // G: geometric mean >= g for a few g
            for (gi, g) in [0.7f32, 0.8, 0.9].iter().enumerate() {
                let f = (0..n).find(|&i| (pts[i] * pot[i]).sqrt() >= *g);
                if f.is_some_and(|i| ious[i] >= 0.5) {
                    fstats[1 + gi] += 1;
                }
            }
            // H: det >= thr and office p >= 0.5
            let f = (0..n).find(|&i| pts[i] >= thr && pot[i] >= 0.5);
            if f.is_some_and(|i| ious[i] >= 0.5) {
                fstats[4] += 1;
            }
            // office alone on truth
            let xot = extract_blocks::<f32>(img, &[truth], oside, Resample::Area).unwrap();
            if office.network.predict(xot.view())[0] == t {
                fstats[5] += 1;
            }
            // any block with det>=thr, office argmax t, iou>=.5
            if (0..n).any(|i| pts[i] >= thr && oam[i] && ious[i] >= 0.5) {
                fstats[6] += 1;
            }
        }
    }
    println!("first-hit iou hist (0..1 by .1, none) {hist:?}");
    scales.sort_by(f64::total_cmp);
    println!(
        "partial-hit block/truth scale {:?}",
        scales
            .iter()
            .map(|v| (v * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
    println!("total {total} argmax_right_on_truth {argmax_right}");
    println!("fusion: det&office-argmax {} | geo .7 {} .8 {} .9 {} | det&office>=.5 {} | office right on truth {} | any det&oam&iou {}", fstats[0], fstats[1], fstats[2], fstats[3], fstats[4], fstats[5], fstats[6]);
    println!(
        "first-hit {} argmax-all {} any-ok-hit {} any-iou>=.5 {} consensus {} refined {}",
        stats[0], stats[1], stats[2], stats[3], stats[4], stats[5]
    );
}

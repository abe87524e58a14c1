//! The figures every experiment writes (PNG): training curves, learned features,
//! reconstructions and sample images. The heavy lifting is in [`crate::figures`].

use crate::data::model_io::Model;
use crate::data::Dataset;
use crate::figures::{image_grid_png_channels, line_chart_png};
use crate::network::conv::{normalize_contrast, ConvFeatures};
use crate::training::train::StageReport;
use anyhow::Result;
use std::path::Path;

/// Loss per iteration of every stage (pre-training of each auto-encoder, softmax,
/// fine-tuning), one line each, log scale.
pub fn training_curves(stages: &[StageReport], title: &str, path: &Path) -> Result<()> {
    let series: Vec<(String, Vec<f64>)> = stages
        .iter()
        .map(|s| {
            let mut h = vec![s.optimization.initial_cost];
            h.extend(&s.optimization.history);
            (s.stage.clone(), h)
        })
        .collect();
    line_chart_png(&series, title, "iteration", "loss", true, path)?;
    Ok(())
}

/// The tile shape for a vector of `n` values: the image shape for the input layer, else the
/// most nearly square factorization (300 → 15 × 20).
fn tile_shape(n: usize, image: Option<(usize, usize)>) -> (usize, usize) {
    if let Some((h, w)) = image.filter(|(h, w)| h * w == n) {
        return (h, w);
    }
    let h = (1..=(n as f64).sqrt() as usize)
        .rev()
        .find(|h| n.is_multiple_of(*h))
        .unwrap_or(1);
    (h, n / h)
}

/// The weights of the first `max_units` hidden units of auto-encoder `layer` (1-based) as a
/// grid of tiles, each min–max normalized (MATLAB's `plotWeights`, UFLDL's `display_network`).
pub fn weights(model: &Model<f32>, layer: usize, max_units: usize, path: &Path) -> Result<()> {
    let aes = &model.network.autoencoders;
    if layer == 0 || layer > aes.len() {
        anyhow::bail!("--layer must be between 1 and {} for this model", aes.len());
    }
    if let (1, Some(f)) = (layer, &model.features) {
        return conv_filters(f, max_units, path);
    }
    let w = &aes[layer - 1].w1; // (hidden, inputs)
    let pre = &model.preprocessing;
    let channels = if layer == 1 { pre.channels() } else { 1 };
    let image = match (layer, pre.image_height, pre.image_width) {
        (1, Some(h), Some(wd)) => Some((h, wd)),
        _ => None,
    };
    let (th, tw) = tile_shape(w.ncols() / channels, image);
    unit_grid(w.view(), max_units, (th, tw, channels), path)
}

/// The first `max_units` rows of `w` as a square-ish grid of `shape` tiles, each min–max
/// normalized.
fn unit_grid(
    w: ndarray::ArrayView2<f32>,
    max_units: usize,
    shape: (usize, usize, usize),
    path: &Path,
) -> Result<()> {
    let tiles: Vec<Vec<f32>> = w
        .rows()
        .into_iter()
        .take(max_units)
        .map(|r| r.to_vec())
        .collect();
    let cols = (tiles.len() as f64).sqrt().ceil() as usize;
    image_grid_png_channels(&tiles, shape, cols, true, None, path)?;
    Ok(())
}

/// The K filters of convolutional features as p×p×c tiles (UFLDL's `displayNetwork` of the
/// whitened features, W·W_zca, and `displayColorNetwork` for colour ones): what each feature
/// responds to in a raw patch.
pub fn conv_filters(f: &ConvFeatures, max_units: usize, path: &Path) -> Result<()> {
    let (p, c) = (f.geometry.patch_size, f.geometry.channels);
    unit_grid(f.filters().view(), max_units, (p, p, c), path)
}

/// What the whitening does (UFLDL's PCA/whitening exercise): `count` patches, one from the
/// centre of each of the first images of `data`, raw (top row), contrast-normalized
/// (middle) and ZCA-whitened with the model's W_zca and μ (bottom), each tile min–max
/// normalized. Whitening flattens the smooth gradients of a photo and leaves its edges.
pub fn whitening(f: &ConvFeatures, data: &Dataset<f32>, count: usize, path: &Path) -> Result<()> {
    let g = &f.geometry;
    let (p, c) = (g.patch_size, g.channels);
    let (y0, x0) = ((g.image_height - p) / 2, (g.image_width - p) / 2);
    let rows: Vec<Vec<f32>> = (0..count.min(data.len()))
        .map(|i| {
            let img = data.inputs.row(i);
            (0..p)
                .flat_map(|dy| {
                    let start = ((y0 + dy) * g.image_width + x0) * c;
                    img.slice(ndarray::s![start..start + p * c]).to_vec()
                })
                .collect()
        })
        .collect();
    if rows.is_empty() {
        anyhow::bail!("no image to draw patches from");
    }
    let raw = ndarray::Array2::from_shape_vec((rows.len(), p * p * c), rows.concat())?;
    let mut normalized = raw.clone();
    normalize_contrast(&mut normalized, g.contrast_epsilon);
    let centred = &normalized - &f.parts.zca_mean;
    let whitened = centred.dot(&f.parts.zca.t());
    let tiles: Vec<Vec<f32>> = [&raw, &normalized, &whitened]
        .iter()
        .flat_map(|m| m.rows().into_iter().map(|r| r.to_vec()).collect::<Vec<_>>())
        .collect();
    let labels: Vec<String> = ["raw", "contrast", "whitened"]
        .iter()
        .flat_map(|name| std::iter::repeat_n(name.to_string(), raw.nrows()))
        .collect();
    image_grid_png_channels(&tiles, (p, p, c), raw.nrows(), true, Some(&labels), path)?;
    Ok(())
}

/// One example per class (the first) next to its reconstruction by auto-encoder 1.
pub fn reconstructions(model: &Model<f32>, data: &Dataset<f32>, path: &Path) -> Result<()> {
    let rows: Vec<usize> = (0..data.n_classes())
        .filter_map(|c| data.labels.iter().position(|&y| y == c))
        .collect();
    let x = data.subset(&rows).inputs;
    let recon = model.network.autoencoders[0].reconstruct(x.view());
    let (h, w) = data
        .image_size
        .unwrap_or_else(|| tile_shape(data.n_features(), None));
    let mut tiles = Vec::new();
    let mut labels = Vec::new();
    for (i, &r) in rows.iter().enumerate() {
        tiles.push(x.row(i).to_vec());
        labels.push(data.class_names[data.labels[r]].clone());
    }
    for (i, &r) in rows.iter().enumerate() {
        tiles.push(recon.row(i).to_vec());
        labels.push(format!("recon. {}", data.class_names[data.labels[r]]));
    }
    let shape = (h, w, data.channels());
    image_grid_png_channels(&tiles, shape, rows.len(), false, Some(&labels), path)?;
    Ok(())
}

/// The first `per_class` images of every class, one row per class.
pub fn samples(data: &Dataset<f32>, per_class: usize, path: &Path) -> Result<()> {
    let (h, w) = data
        .image_size
        .unwrap_or_else(|| tile_shape(data.n_features(), None));
    let mut tiles = Vec::new();
    let mut labels = Vec::new();
    for class in 0..data.n_classes() {
        for i in (0..data.len())
            .filter(|&i| data.labels[i] == class)
            .take(per_class)
        {
            tiles.push(data.inputs.row(i).to_vec());
            labels.push(data.class_names[class].clone());
        }
    }
    let shape = (h, w, data.channels());
    image_grid_png_channels(&tiles, shape, per_class, false, Some(&labels), path)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_are_as_square_as_the_size_allows() {
        assert_eq!(tile_shape(2500, Some((50, 50))), (50, 50));
        assert_eq!(tile_shape(300, None), (15, 20)); // 15·20 = 300, the closest pair to √300 ≈ 17.3
        assert_eq!(tile_shape(7, None), (1, 7)); // a prime has only 1 × 7
    }
}

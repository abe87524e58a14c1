//! Data sets: a matrix of examples (one row per example) with integer class labels.
//!
//! Two sources are supported:
//! - an **image folder** ([`load_image_folder`]): one sub-folder per class, as the thesis'
//!   object and scene data sets (Section 4, Table 1) are organised;
//! - **IDX** files ([`load_idx`]), the MNIST format used by the UFLDL exercises the thesis'
//!   sparse auto-encoder follows;
//! - **CIFAR-10 batches** ([`cifar::load_cifar`]), binary or pickled, in a folder or in the
//!   `.tar.gz` archives their authors ship ([`cifar_archive::load_archive`]).
//!
//! Beside a model saved by the Python package, [`classes::read_classes`] reads its labels'
//! dtype and values (`classes.json`).
//!
//! Every image goes through the single preprocessing [`image_to_input`]: grayscale, resize to
//! `S×S`, scale to `[0, 1]`, flatten **row-major** (`pixel (y, x)` is feature `y·S + x`).
//! MATLAB flattens column-major (`img(:)`); since every stage of bidirnet (training, figures)
//! uses the same row-major order, only weights exchanged with MATLAB code would need a
//! transpose.

pub mod annotations;
pub mod cifar;
pub mod cifar_archive;
pub mod classes;
pub mod dataset;
pub mod folder;
pub mod idx;
pub mod model_io;
pub mod pickle;

pub use dataset::{
    image_to_input, preprocess_channels, preprocess_dynamic, rgb_image_to_input, split_per_class,
    Dataset, RESIZE_FILTER_NAME,
};

pub use folder::{
    decode_image, load_image_folder, load_image_folder_channels, load_image_folder_classes,
    MAX_IMAGE_ALLOC, MAX_IMAGE_SIDE,
};
pub use idx::{load_idx, parse_idx};

//! Scenes for the randomized object localizer (section 4.2, Figure 14): boxes inside the
//! image, square and non-overlapping, the index round-trips through `scenes.json`, and the
//! same seed gives the same scenes.

use synth::{
    generate_scene, generate_scenes_seeded, read_scenes_json, write_scenes, OfficeClass,
    SceneConfig, SynthError,
};

/// 12 scenes at the default 320 × 240 size: enough to see one- and two-object scenes
/// (objects_max = 2) and most classes, small enough to stay well under a second.
const N: usize = 12;

#[test]
fn boxes_are_square_inside_and_disjoint() {
    let cfg = SceneConfig::default();
    let scenes = generate_scenes_seeded(&cfg, N, 9).unwrap();
    let (lo, hi) = cfg.side_range();
    // The defaults' 0.25 and 0.5 of the 240-px height.
    assert_eq!((lo, hi), (60, 120));
    let mut counts = [0usize; 3];
    for s in &scenes {
        assert_eq!(s.image.dimensions(), (cfg.width, cfg.height));
        counts[s.objects.len()] += 1;
        for (i, a) in s.objects.iter().enumerate() {
            assert_eq!(a.w, a.h);
            assert!((lo..=hi).contains(&a.w), "{a:?}");
            assert!(a.x + a.w <= cfg.width && a.y + a.h <= cfg.height, "{a:?}");
            assert_eq!(a.label, a.class.index());
            for b in &s.objects[i + 1..] {
                assert!(!synth::scenes::overlap(&a.rect(), &b.rect()), "{a:?} {b:?}");
            }
        }
    }
    assert_eq!(counts[0], 0);
    assert!(
        counts[1] > 0 && counts[2] > 0,
        "both counts occur: {counts:?}"
    );
}

#[test]
fn scenes_are_deterministic_and_honour_classes() {
    let cfg = SceneConfig::default();
    let a = generate_scenes_seeded(&cfg, 3, 1).unwrap();
    assert_eq!(a, generate_scenes_seeded(&cfg, 3, 1).unwrap());
    assert_ne!(a, generate_scenes_seeded(&cfg, 3, 2).unwrap());
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(4);
    let only = [OfficeClass::Sofa];
    for _ in 0..3 {
        let s = generate_scene(&cfg, &only, &mut rng).unwrap();
        assert!(s.objects.iter().all(|o| o.class == OfficeClass::Sofa));
    }
    assert!(generate_scene(&cfg, &[], &mut rng).is_err());
}

#[test]
fn config_validation() {
    assert!(SceneConfig::default().validate().is_ok());
    let bad = [
        SceneConfig {
            objects_min: 0,
            ..Default::default()
        },
        SceneConfig {
            objects_min: 3,
            objects_max: 2,
            ..Default::default()
        },
        SceneConfig {
            min_object_frac: 0.6,
            max_object_frac: 0.5,
            ..Default::default()
        },
        // Three 240-px boxes cannot sit side by side in 320 px.
        SceneConfig {
            objects_max: 3,
            max_object_frac: 1.0,
            ..Default::default()
        },
        // 0.05 of 240 px is a 12-px box, below the 16-px minimum.
        SceneConfig {
            min_object_frac: 0.05,
            ..Default::default()
        },
    ];
    for b in bad {
        assert!(b.validate().is_err(), "{b:?}");
    }
    let cfg: SceneConfig = serde_json::from_str(r#"{"width": 400}"#).unwrap();
    assert_eq!(cfg.width, 400);
    assert!(serde_json::from_str::<SceneConfig>(r#"{"objects": 2}"#).is_err());
}

#[test]
fn write_and_read_back() {
    let dir = std::env::temp_dir().join(format!("synth-scenes-{}", std::process::id()));
    let scenes = generate_scenes_seeded(&SceneConfig::default(), 3, 5).unwrap();
    assert_eq!(write_scenes(&dir, &scenes).unwrap(), 3);
    let index = read_scenes_json(&dir.join("scenes.json")).unwrap();
    assert_eq!((index.width, index.height), (320, 240));
    assert_eq!(index.scenes.len(), 3);
    for (entry, s) in index.scenes.iter().zip(&scenes) {
        assert_eq!(entry.objects, s.objects);
        let img = image::open(dir.join(&entry.file)).unwrap().to_luma8();
        assert_eq!(img, s.image);
    }
    assert_eq!(index.scenes[2].file, "scene_0002.png");
    let text = std::fs::read_to_string(dir.join("scenes.json")).unwrap();
    assert!(text.contains(&format!(
        "\"class\": \"{}\"",
        scenes[0].objects[0].class.name()
    )));

    // A broken index names its file.
    let broken = dir.join("broken.json");
    std::fs::write(&broken, text.replace("\"label\": ", "\"label\": 9")).unwrap();
    let err = read_scenes_json(&broken).unwrap_err();
    assert!(matches!(err, SynthError::BadIndex { .. }), "{err}");
    assert!(err.to_string().contains("broken.json"), "{err}");
    std::fs::write(&broken, "{").unwrap();
    let err = read_scenes_json(&broken).unwrap_err();
    assert!(err.to_string().contains("broken.json"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

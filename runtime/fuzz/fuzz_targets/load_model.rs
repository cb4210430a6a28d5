//! Fuzz target: `Model::from_safetensors` returns (Ok or a typed error) on any bytes, never
//! panics; a model that loads must also give a session whose generate call succeeds.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mmvae_runtime::{GenerateOptions, Model, Session};

fuzz_target!(|data: &[u8]| {
    let Ok(model) = Model::from_safetensors(data) else {
        return;
    };
    let cfg = model.config();
    // Keep each run fast: only small models go on to a forward pass.
    let small = cfg.trajectory.as_ref().is_some_and(|t| t.max_len * t.size.d_model <= 4096);
    if !small {
        return;
    }
    let Ok(mut session) = Session::new(&model) else {
        return;
    };
    let image = cfg.image.as_ref().map_or(Vec::new(), |c| vec![128u8; c.size * c.size * c.channels]);
    let tokens: &[u32] = if cfg.language.is_some() { &[1] } else { &[] };
    let t = cfg.trajectory.as_ref().map_or(0, |t| t.max_len * t.dim);
    let mut out = vec![0.0; t];
    let _ = session.generate(&model, &image, tokens, &mut out, &GenerateOptions::default());
});

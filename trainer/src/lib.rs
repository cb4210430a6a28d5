//! mmvae-trainer: candle models, losses and the training loop that export mmvae model files.

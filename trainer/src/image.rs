//! Image encoder (CNN with optional CoordConv and spatial-softmax head) and decoder
//! (linears + transposed convolutions, sigmoid), as docs/model-format.md describes them.

use candle_core::{DType, Device, Result, Tensor, D};
use candle_nn::VarBuilder;
use mmvae_runtime::{ImageConfig, ImageHead};

use crate::conv::{Activation, Conv, ConvTranspose};
use crate::mixing::Gaussian;
use crate::nn::{linear, Linear};

/// `n` values evenly spaced over [-1, 1] (0 for a single value).
fn linspace(n: usize) -> Vec<f32> {
    (0..n)
        .map(|j| match n {
            1 => 0.0,
            _ => -1.0 + 2.0 * j as f32 / (n - 1) as f32,
        })
        .collect()
}

/// u8 HWC images (b, s, s, 3) -> f32 CHW in [0, 1] (b, 3, s, s). On the CPU one pass; candle's
/// composition (a cast, then a division over the permuted, strided view) was two, the second
/// indexing every value through the strides.
pub fn to_chw_unit(images: &Tensor) -> Result<Tensor> {
    if !images.device().is_cpu() || images.dtype() != DType::U8 {
        return to_chw_unit_composed(images);
    }
    let (b, h, w, c) = images.dims4()?;
    let hwc = images.flatten_all()?.to_vec1::<u8>()?;
    // Candle's `/ 255.0` is the affine map v * (1 / 255) + 0 in f32: the same bits here.
    let (scale, zero) = ((1.0f64 / 255.0) as f32, 0f32);
    let mut chw = Vec::with_capacity(hwc.len());
    for image in hwc.chunks_exact(h * w * c) {
        for channel in 0..c {
            let values = image[channel..].iter().step_by(c);
            chw.extend(values.map(|&v| v as f32 * scale + zero));
        }
    }
    Tensor::from_vec(chw, (b, c, h, w), images.device())
}

/// `to_chw_unit` by candle's ops (other devices).
fn to_chw_unit_composed(images: &Tensor) -> Result<Tensor> {
    (images.to_dtype(DType::F32)?.permute((0, 3, 1, 2))? / 255.0)?.contiguous()
}

/// What FiLMs an image expert: the words' expert mean (b, latent) with the rows (b, 1) of 1 or
/// 0 it modulates (None: every row), or the trajectory's on every row.
#[derive(Default, Clone, Copy)]
pub struct Film<'a> {
    pub words: Option<(&'a Tensor, Option<&'a Tensor>)>,
    pub trajectory: Option<&'a Tensor>,
}

pub struct ImageEncoder {
    convs: Vec<Conv>,
    fc: Linear,
    film: Option<Linear>, // latent -> 2 * hidden: the instruction's scale, then shift
    film_trajectory: Option<Linear>, // the same, of the trajectory's expert mean
    mu: Linear,
    logvar: Linear,
    head: ImageHead,
    coord: Option<Tensor>,  // (1, 2, s, s): x then y channel, when coord_conv
    grid: (Tensor, Tensor), // (1, 1, h*w) each: the x and y of every cell of the last map
}

impl ImageEncoder {
    pub fn load(c: &ImageConfig, latent: usize, vb: VarBuilder) -> Result<Self> {
        let mut convs = Vec::with_capacity(c.enc_convs.len());
        let mut inp = c.in_channels();
        for (i, s) in c.enc_convs.iter().enumerate() {
            convs.push(Conv::load(inp, s, vb.pp(format!("convs.{i}")))?);
            inp = s.out;
        }
        let device = vb.device();
        let coord = c
            .coord_conv
            .then(|| coord_channels(c.size, device))
            .transpose()?;
        let (_, side) = c.enc_feature_map();
        Ok(Self {
            convs,
            fc: linear(c.head_features(), c.enc_hidden, vb.pp("fc"))?,
            film: c
                .film
                .then(|| linear(latent, 2 * c.enc_hidden, vb.pp("film")))
                .transpose()?,
            film_trajectory: c
                .film_trajectory
                .then(|| linear(latent, 2 * c.enc_hidden, vb.pp("film_trajectory")))
                .transpose()?,
            mu: linear(c.enc_hidden, latent, vb.pp("mu"))?,
            logvar: linear(c.enc_hidden, latent, vb.pp("logvar"))?,
            head: c.enc_head,
            coord,
            grid: cell_grid(side, device)?,
        })
    }

    /// `images` u8 (b, s, s, 3) -> the posterior (b, latent), the hidden layer modulated by what
    /// `film` gives where the encoder has its FiLM layer (on the rows it names).
    pub fn forward(&self, images: &Tensor, film: &Film) -> Result<Gaussian> {
        self.head(&self.features(images)?, film)
    }

    /// `forward`'s posterior beside the one FiLMed by `trajectory` (b, latent) on every row (the
    /// captioning expert), from one pass of the convolutions.
    pub fn forward_with_captioning(
        &self,
        images: &Tensor,
        film: &Film,
        trajectory: &Tensor,
    ) -> Result<(Gaussian, Gaussian)> {
        let feats = self.features(images)?;
        let captioning = Film {
            trajectory: Some(trajectory),
            ..Film::default()
        };
        Ok((self.head(&feats, film)?, self.head(&feats, &captioning)?))
    }

    /// The convolutions and the head's features (b, F) of `images` u8 (b, s, s, 3).
    fn features(&self, images: &Tensor) -> Result<Tensor> {
        let mut x = to_chw_unit(images)?;
        if let Some(c) = &self.coord {
            let b = x.dim(0)?;
            x = Tensor::cat(&[&x, &c.broadcast_as((b, 2, c.dim(2)?, c.dim(3)?))?], 1)?;
        }
        for conv in &self.convs {
            x = conv.forward(&x, Activation::Relu)?;
        }
        match self.head {
            ImageHead::Flatten => x.flatten_from(1),
            ImageHead::SpatialSoftmax => self.spatial_softmax(&x),
        }
    }

    /// The fc layer, FiLMed by what `film` gives, and the posterior heads.
    fn head(&self, feats: &Tensor, film: &Film) -> Result<Gaussian> {
        let modulation = |layer: &Option<Linear>, by: Option<(&Tensor, Option<&Tensor>)>| {
            let (Some(layer), Some((mu, rows))) = (layer, by) else {
                return Ok(None);
            };
            let p = layer.forward(mu)?;
            match rows {
                Some(r) => p.broadcast_mul(r).map(Some),
                None => Ok(Some(p)),
            }
        };
        let p = match (
            modulation(&self.film, film.words)?,
            modulation(&self.film_trajectory, film.trajectory.map(|m| (m, None)))?,
        ) {
            (Some(a), Some(b)) => Some((a + b)?),
            (a, b) => a.or(b),
        };
        let h = match p {
            Some(p) => {
                let hidden = self.fc.forward(feats)?;
                let (scale, shift) = p
                    .chunk(2, D::Minus1)
                    .map(|v| (v[0].clone(), v[1].clone()))?;
                ((&hidden * (scale + 1.0)?)? + shift)?.relu()?
            }
            _ => self.fc.forward_act(feats, Activation::Relu)?,
        };
        Ok(Gaussian {
            mu: self.mu.forward(&h)?,
            logvar: self.logvar.forward(&h)?,
        })
    }

    /// (b, c, h, w) -> (b, 2c): expected x and y of each channel's softmax map, x0, y0, x1, ...
    fn spatial_softmax(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, _, _) = x.dims4()?;
        let p = crate::fused::softmax::softmax_last(&x.flatten_from(2)?)?;
        let ex = p.broadcast_mul(&self.grid.0)?.sum_keepdim(D::Minus1)?;
        let ey = p.broadcast_mul(&self.grid.1)?.sum_keepdim(D::Minus1)?;
        Tensor::cat(&[ex, ey], D::Minus1)?.reshape((b, 2 * c))
    }
}

/// (1, 2, s, s): channel 0 is x (linear over columns), channel 1 is y (over rows).
fn coord_channels(s: usize, device: &Device) -> Result<Tensor> {
    let (xs, ys) = cell_grid(s, device)?;
    Tensor::cat(&[xs, ys], 1)?.reshape((1, 2, s, s))
}

/// The x and y in [-1, 1] of every cell of an (s, s) map, row-major, each (1, 1, s*s).
fn cell_grid(s: usize, device: &Device) -> Result<(Tensor, Tensor)> {
    let l = linspace(s);
    let xs: Vec<f32> = (0..s * s).map(|i| l[i % s]).collect();
    let ys: Vec<f32> = (0..s * s).map(|i| l[i / s]).collect();
    Ok((
        Tensor::from_vec(xs, (1, 1, s * s), device)?,
        Tensor::from_vec(ys, (1, 1, s * s), device)?,
    ))
}

pub struct ImageDecoder {
    fcs: Vec<Linear>,
    deconvs: Vec<ConvTranspose>,
    map: (usize, usize), // (dec_channels, dec_size)
}

impl ImageDecoder {
    pub fn load(c: &ImageConfig, latent: usize, vb: VarBuilder) -> Result<Self> {
        let mut fcs = Vec::with_capacity(c.dec_hidden.len());
        let mut inp = latent;
        for (j, &h) in c.dec_hidden.iter().enumerate() {
            fcs.push(linear(inp, h, vb.pp(format!("fcs.{j}")))?);
            inp = h;
        }
        let mut deconvs = Vec::with_capacity(c.dec_convs.len());
        let mut inp = c.dec_channels;
        for (j, s) in c.dec_convs.iter().enumerate() {
            deconvs.push(ConvTranspose::load(inp, s, vb.pp(format!("deconvs.{j}")))?);
            inp = s.out;
        }
        Ok(Self {
            fcs,
            deconvs,
            map: (c.dec_channels, c.dec_size),
        })
    }

    /// z (b, latent) -> pixel means in [0, 1], CHW (b, channels, size, size).
    pub fn forward(&self, z: &Tensor) -> Result<Tensor> {
        let mut x = z.clone();
        for fc in &self.fcs {
            x = fc.forward_act(&x, Activation::Relu)?;
        }
        let (c, s) = self.map;
        x = x.reshape((x.dim(0)?, c, s, s))?;
        if self.deconvs.is_empty() {
            return candle_nn::ops::sigmoid(&x);
        }
        for (j, d) in self.deconvs.iter().enumerate() {
            let last = j + 1 == self.deconvs.len();
            let act = if last {
                Activation::Sigmoid
            } else {
                Activation::Relu
            };
            x = d.forward(&x, act)?;
        }
        Ok(x)
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor};

    #[test]
    fn the_one_pass_conversion_gives_the_compositions_bits() {
        let bytes: Vec<u8> = (0..2 * 5 * 5 * 3).map(|i| (i * 37 % 256) as u8).collect();
        let images = Tensor::from_vec(bytes, (2, 5, 5, 3), &Device::Cpu).unwrap();
        let ours = super::to_chw_unit(&images).unwrap();
        let theirs = super::to_chw_unit_composed(&images).unwrap();
        assert_eq!(ours.dims(), theirs.dims());
        let bits = |t: &Tensor| -> Vec<u32> {
            let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            v.into_iter().map(f32::to_bits).collect()
        };
        assert_eq!(bits(&ours), bits(&theirs));
    }
}

//! A 2-D convolution as image-to-column copies and matrix products, on
//! contiguous f32 NCHW slices: the forward pass and all three gradients.
//!
//! burn's flex backend computes a convolution's weight gradient as another
//! convolution whose kernel is the whole output gradient (a product with
//! nine columns), and its input gradient as a transposed convolution that
//! scatters element by element. Here each gradient is one product per image
//! (the way Caffe and PyTorch's own CPU fallback do it), with the images
//! split over threads. Sums over images run in fixed groups added in order,
//! so the result does not depend on the thread count.

use std::borrow::Cow;

use rayon::prelude::*;

use super::dense::matmul;

/// The fewest columns (images times output positions) one product gets.
const MIN_COLUMNS: usize = 256;

/// A kernel tap that reads the padding.
const PADDING: u32 = u32::MAX;

/// Images per partial sum of a transposed convolution's bias gradient.
const IMAGES_PER_GROUP: usize = 4;

/// The sizes of one convolution (groups 1, dilation 1, symmetric padding).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeometry {
    pub batch: usize,
    pub c_in: usize,
    pub h: usize,
    pub w: usize,
    pub c_out: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: [usize; 2],
    pub padding: [usize; 2],
    pub ho: usize,
    pub wo: usize,
}

impl ConvGeometry {
    /// `x`: [B, C_in, H, W]; `weight`: [C_out, C_in, kh, kw]. None when the
    /// shapes do not fit (other channels, or a kernel larger than the padded input).
    pub fn new(x: [usize; 4], weight: [usize; 4], stride: [usize; 2], padding: [usize; 2]) -> Option<Self> {
        let [batch, c_in, h, w] = x;
        let [c_out, wc_in, kh, kw] = weight;
        if wc_in != c_in || stride.contains(&0) || kh == 0 || kw == 0 || h + 2 * padding[0] < kh || w + 2 * padding[1] < kw {
            return None;
        }
        let ho = (h + 2 * padding[0] - kh) / stride[0] + 1;
        let wo = (w + 2 * padding[1] - kw) / stride[1] + 1;
        Some(Self { batch, c_in, h, w, c_out, kh, kw, stride, padding, ho, wo })
    }

    /// Rows of an image's column matrix: C_in kh kw.
    fn k(&self) -> usize {
        self.c_in * self.kh * self.kw
    }

    /// Output positions per image.
    fn n(&self) -> usize {
        self.ho * self.wo
    }

    fn x_len(&self) -> usize {
        self.c_in * self.h * self.w
    }

    fn y_len(&self) -> usize {
        self.c_out * self.n()
    }

    /// A 1 x 1 kernel, stride 1, no padding: the image is its own column matrix.
    fn pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == [1, 1] && self.padding == [0, 0]
    }

    /// For kernel tap `t` along one axis: the output indices `lo..hi` whose
    /// input index `o s + t - p` falls inside `0..size` (the rest read padding).
    fn inside(outputs: usize, t: usize, stride: usize, pad: usize, size: usize) -> (usize, usize) {
        let lo = pad.saturating_sub(t).div_ceil(stride);
        let hi = if size + pad > t { ((size + pad - t - 1) / stride + 1).min(outputs) } else { 0 };
        (lo.min(hi), hi)
    }

    /// Outputs narrower than this are copied through a table of source
    /// indices (a row of a 4 x 4 latent is too short to copy as a run).
    const NARROW: usize = 16;

    /// For each kernel tap and output position, the input position it reads
    /// within a channel's plane, or `PADDING`: [kh kw, Ho Wo]; empty where
    /// the outputs are wide enough to copy as runs (the table is not read).
    /// Built once per pass, not per group of images.
    fn taps(&self) -> Vec<u32> {
        if self.wo >= Self::NARROW {
            return Vec::new();
        }
        let mut taps = Vec::with_capacity(self.kh * self.kw * self.n());
        for ki in 0..self.kh {
            for kj in 0..self.kw {
                for oh in 0..self.ho {
                    for ow in 0..self.wo {
                        let ih = (oh * self.stride[0] + ki).checked_sub(self.padding[0]).filter(|&i| i < self.h);
                        let iw = (ow * self.stride[1] + kj).checked_sub(self.padding[1]).filter(|&i| i < self.w);
                        taps.push(ih.zip(iw).map_or(PADDING, |(ih, iw)| (ih * self.w + iw) as u32));
                    }
                }
            }
        }
        taps
    }

    /// One image's column matrix, [C_in kh kw, Ho Wo], at column `at` of a
    /// matrix whose rows are `ld` long.
    fn im2col(&self, x: &[f32], cols: &mut [f32], ld: usize, at: usize, taps: &[u32]) {
        if self.wo < Self::NARROW {
            let (n, plane, per_channel) = (self.n(), self.h * self.w, self.kh * self.kw);
            for (r, taps) in (0..self.c_in * per_channel).zip(taps.chunks(n).cycle()) {
                let src = &x[(r / per_channel) * plane..][..plane];
                for (o, &t) in cols[r * ld + at..][..n].iter_mut().zip(taps) {
                    *o = if t == PADDING { 0.0 } else { src[t as usize] };
                }
            }
            return;
        }
        let (n, [sh, sw], [ph, pw]) = (self.n(), self.stride, self.padding);
        for ci in 0..self.c_in {
            let plane = &x[ci * self.h * self.w..(ci + 1) * self.h * self.w];
            for ki in 0..self.kh {
                let (oh_lo, oh_hi) = Self::inside(self.ho, ki, sh, ph, self.h);
                for kj in 0..self.kw {
                    let (ow_lo, ow_hi) = Self::inside(self.wo, kj, sw, pw, self.w);
                    let row = &mut cols[((ci * self.kh + ki) * self.kw + kj) * ld + at..][..n];
                    row[..oh_lo * self.wo].fill(0.0);
                    row[oh_hi * self.wo..].fill(0.0);
                    for oh in oh_lo..oh_hi {
                        let out = &mut row[oh * self.wo..(oh + 1) * self.wo];
                        let line = &plane[(oh * sh + ki - ph) * self.w..][..self.w];
                        out[..ow_lo].fill(0.0);
                        out[ow_hi..].fill(0.0);
                        if ow_hi > ow_lo {
                            let first = ow_lo * sw + kj - pw;
                            if sw == 1 {
                                out[ow_lo..ow_hi].copy_from_slice(&line[first..first + ow_hi - ow_lo]);
                            } else {
                                for (o, v) in out[ow_lo..ow_hi].iter_mut().zip(line[first..].iter().step_by(sw)) {
                                    *o = *v;
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// Adds a column matrix back onto one image (the adjoint of `im2col`).
    fn col2im(&self, cols: &[f32], ld: usize, at: usize, x: &mut [f32], taps: &[u32]) {
        if self.wo < Self::NARROW {
            let (n, plane, per_channel) = (self.n(), self.h * self.w, self.kh * self.kw);
            for (r, taps) in (0..self.c_in * per_channel).zip(taps.chunks(n).cycle()) {
                let dst = &mut x[(r / per_channel) * plane..][..plane];
                for (&v, &t) in cols[r * ld + at..][..n].iter().zip(taps) {
                    if t != PADDING {
                        dst[t as usize] += v;
                    }
                }
            }
            return;
        }
        let (n, [sh, sw], [ph, pw]) = (self.n(), self.stride, self.padding);
        for ci in 0..self.c_in {
            let plane = &mut x[ci * self.h * self.w..(ci + 1) * self.h * self.w];
            for ki in 0..self.kh {
                let (oh_lo, oh_hi) = Self::inside(self.ho, ki, sh, ph, self.h);
                for kj in 0..self.kw {
                    let (ow_lo, ow_hi) = Self::inside(self.wo, kj, sw, pw, self.w);
                    if ow_hi <= ow_lo {
                        continue;
                    }
                    let row = &cols[((ci * self.kh + ki) * self.kw + kj) * ld + at..][..n];
                    for oh in oh_lo..oh_hi {
                        let src = &row[oh * self.wo + ow_lo..oh * self.wo + ow_hi];
                        let line = &mut plane[(oh * sh + ki - ph) * self.w..][..self.w];
                        let first = ow_lo * sw + kj - pw;
                        if sw == 1 {
                            line[first..first + src.len()].iter_mut().zip(src).for_each(|(d, v)| *d += v);
                        } else {
                            line[first..].iter_mut().step_by(sw).zip(src).for_each(|(d, v)| *d += v);
                        }
                    }
                }
            }
        }
    }

    /// Images per matrix product: enough that a product has at least
    /// `MIN_COLUMNS` columns (a 4 x 4 latent alone makes a product too thin
    /// for the kernels), and one image where an image is that wide already.
    /// Fixed by the shapes alone, so sums over groups do not depend on the threads.
    fn images_per_group(&self) -> usize {
        MIN_COLUMNS.div_ceil(self.n().max(1)).clamp(1, self.batch.max(1))
    }

    /// `f(first image, images, chunk)` for each group's chunk of `out` (`len`
    /// values per image); groups on threads when there are several (each
    /// product then runs on one), else the product itself may use them.
    fn per_group(&self, out: &mut [f32], len: usize, f: impl Fn(usize, usize, &mut [f32]) + Sync) {
        let g = self.images_per_group();
        let run = |(i, chunk): (usize, &mut [f32])| f(i * g, chunk.len() / len, chunk);
        if self.batch > g {
            out.par_chunks_mut(g * len).enumerate().for_each(run);
        } else {
            out.chunks_mut(g * len).enumerate().for_each(run);
        }
    }

    /// The column matrix of images `first..first + m`: [C_in kh kw, m Ho Wo]
    /// (one image of a 1 x 1 convolution is its own).
    fn group_columns<'a>(&self, x: &'a [f32], first: usize, m: usize, taps: &[u32]) -> Cow<'a, [f32]> {
        if self.pointwise() && m == 1 {
            return Cow::Borrowed(&x[first * self.x_len()..][..self.x_len()]);
        }
        let (k, n) = (self.k(), self.n());
        let mut cols = vec![0.0; k * m * n];
        for i in 0..m {
            let xb = &x[(first + i) * self.x_len()..][..self.x_len()];
            if self.pointwise() {
                for (row, src) in xb.chunks(n).enumerate() {
                    cols[row * m * n + i * n..][..n].copy_from_slice(src);
                }
            } else {
                self.im2col(xb, &mut cols, m * n, i * n, taps);
            }
        }
        Cow::Owned(cols)
    }

    /// [m, C, N] images as one [C, m N] matrix (one image is one already), and back.
    fn to_channel_major(images: &[f32], m: usize, c: usize, n: usize) -> Cow<'_, [f32]> {
        if m == 1 {
            return Cow::Borrowed(images);
        }
        let mut out = vec![0.0; images.len()];
        for i in 0..m {
            for ch in 0..c {
                out[ch * m * n + i * n..][..n].copy_from_slice(&images[(i * c + ch) * n..][..n]);
            }
        }
        Cow::Owned(out)
    }

    fn from_channel_major(matrix: &[f32], images: &mut [f32], m: usize, c: usize, n: usize) {
        for i in 0..m {
            for ch in 0..c {
                images[(i * c + ch) * n..][..n].copy_from_slice(&matrix[ch * m * n + i * n..][..n]);
            }
        }
    }

    /// y = conv(x, weight) + bias: [B, C_out, Ho, Wo].
    pub fn forward(&self, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
        self.check(x, weight);
        let (k, n) = (self.k(), self.n());
        let mut y = vec![0.0; self.batch * self.y_len()];
        let taps = self.taps();
        self.per_group(&mut y, self.y_len(), |first, m, yg| {
            // One image's output is its own [C_out, N] matrix: the product writes it in place.
            let mut staged = if m == 1 { None } else { Some(vec![0.0; self.c_out * m * n]) };
            let out = staged.as_deref_mut().unwrap_or(yg);
            if let Some(bias) = bias {
                for (row, &v) in out.chunks_mut(m * n).zip(bias) {
                    row.fill(v);
                }
            }
            let cols = self.group_columns(x, first, m, &taps);
            matmul(out, weight, &cols, self.c_out, k, m * n, false, false, bias.is_some());
            if let Some(out) = staged {
                Self::from_channel_major(&out, yg, m, self.c_out, n);
            }
        });
        y
    }

    /// The input's gradient from the output's: [B, C_in, H, W].
    pub fn backward_x(&self, weight: &[f32], dy: &[f32]) -> Vec<f32> {
        assert_eq!(dy.len(), self.batch * self.y_len(), "conv output gradient");
        let (k, n) = (self.k(), self.n());
        let mut dx = vec![0.0; self.batch * self.x_len()];
        let taps = self.taps();
        self.per_group(&mut dx, self.x_len(), |first, m, dxg| {
            let dyg = Self::to_channel_major(&dy[first * self.y_len()..][..m * self.y_len()], m, self.c_out, n);
            if self.pointwise() && m == 1 {
                matmul(dxg, weight, &dyg, k, self.c_out, n, true, false, false);
                return;
            }
            let mut cols = vec![0.0; k * m * n];
            matmul(&mut cols, weight, &dyg, k, self.c_out, m * n, true, false, false);
            if self.pointwise() {
                Self::from_channel_major(&cols, dxg, m, k, n);
            } else {
                for (i, dxb) in dxg.chunks_mut(self.x_len()).enumerate() {
                    self.col2im(&cols, m * n, i * n, dxb, &taps);
                }
            }
        });
        dx
    }

    /// The weight's and the bias's gradients: ([C_out, C_in, kh, kw], [C_out]).
    pub fn backward_params(&self, x: &[f32], dy: &[f32]) -> (Vec<f32>, Vec<f32>) {
        assert_eq!(x.len(), self.batch * self.x_len(), "conv input");
        assert_eq!(dy.len(), self.batch * self.y_len(), "conv output gradient");
        let (k, n, g) = (self.k(), self.n(), self.images_per_group());
        let taps = self.taps();
        let partial = |group: usize| {
            let (first, m) = (group * g, g.min(self.batch - group * g));
            let cols = self.group_columns(x, first, m, &taps);
            let dyg = Self::to_channel_major(&dy[first * self.y_len()..][..m * self.y_len()], m, self.c_out, n);
            let mut dw = vec![0.0; self.c_out * k];
            matmul(&mut dw, &dyg, &cols, self.c_out, m * n, k, false, true, false);
            let db: Vec<f32> = dyg.chunks(m * n).map(|row| row.iter().sum()).collect();
            (dw, db)
        };
        let groups = self.batch.div_ceil(g);
        let partials: Vec<(Vec<f32>, Vec<f32>)> = if groups > 1 { (0..groups).into_par_iter().map(partial).collect() } else { (0..groups).map(partial).collect() };
        let (mut dw, mut db) = (vec![0.0; self.c_out * k], vec![0.0; self.c_out]);
        for (gw, gb) in &partials {
            dw.iter_mut().zip(gw).for_each(|(d, g)| *d += g);
            db.iter_mut().zip(gb).for_each(|(d, g)| *d += g);
        }
        (dw, db)
    }

    /// The transposed convolution of `x` ([B, C_out, Ho, Wo], this
    /// convolution's output side) with `weight`, plus a bias per input
    /// channel: [B, C_in, H, W]. It is the input gradient with `x` in the
    /// output gradient's place.
    pub fn transposed(&self, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
        let mut y = self.backward_x(weight, x);
        if let Some(bias) = bias {
            let plane = self.h * self.w;
            for image in y.chunks_mut(self.x_len()) {
                for (channel, &v) in image.chunks_mut(plane).zip(bias) {
                    channel.iter_mut().for_each(|y| *y += v);
                }
            }
        }
        y
    }

    /// The sum of `dy` ([B, C, plane]) over images and positions, per channel,
    /// in the same fixed groups as the weight gradient.
    pub fn channel_sums(dy: &[f32], batch: usize, channels: usize) -> Vec<f32> {
        let plane = dy.len() / (batch * channels).max(1);
        let groups: Vec<Vec<f32>> = (0..batch.div_ceil(IMAGES_PER_GROUP))
            .into_par_iter()
            .map(|g| {
                let mut sums = vec![0.0; channels];
                for image in dy.chunks(channels * plane).skip(g * IMAGES_PER_GROUP).take(IMAGES_PER_GROUP) {
                    for (s, channel) in sums.iter_mut().zip(image.chunks(plane)) {
                        *s += channel.iter().sum::<f32>();
                    }
                }
                sums
            })
            .collect();
        let mut sums = vec![0.0; channels];
        for g in &groups {
            sums.iter_mut().zip(g).for_each(|(s, v)| *s += v);
        }
        sums
    }

    fn check(&self, x: &[f32], weight: &[f32]) {
        assert_eq!(x.len(), self.batch * self.x_len(), "conv input");
        assert_eq!(weight.len(), self.c_out * self.k(), "conv weight");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, salt: u32) -> Vec<f32> {
        (0..len).map(|i| (((i as u32).wrapping_mul(2654435761) ^ salt.wrapping_mul(40503)) % 1000) as f32 / 500.0 - 1.0).collect()
    }

    /// The definition, in f64: y[b, o, i, j] = bias[o] + sum x[b, c, i s - p + u, j s - p + v] w[o, c, u, v].
    fn naive(g: &ConvGeometry, x: &[f32], w: &[f32], bias: &[f32]) -> Vec<f64> {
        let mut y = vec![0.0; g.batch * g.c_out * g.ho * g.wo];
        for b in 0..g.batch {
            for o in 0..g.c_out {
                for i in 0..g.ho {
                    for j in 0..g.wo {
                        let mut s = bias[o] as f64;
                        for c in 0..g.c_in {
                            for u in 0..g.kh {
                                for v in 0..g.kw {
                                    let (ih, iw) = ((i * g.stride[0] + u) as isize - g.padding[0] as isize, (j * g.stride[1] + v) as isize - g.padding[1] as isize);
                                    if ih >= 0 && iw >= 0 && (ih as usize) < g.h && (iw as usize) < g.w {
                                        s += x[((b * g.c_in + c) * g.h + ih as usize) * g.w + iw as usize] as f64 * w[((o * g.c_in + c) * g.kh + u) * g.kw + v] as f64;
                                    }
                                }
                            }
                        }
                        y[((b * g.c_out + o) * g.ho + i) * g.wo + j] = s;
                    }
                }
            }
        }
        y
    }

    fn close(got: &[f32], want: &[f64], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}: length");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((*g as f64 - w).abs() < 1e-3 * (1.0 + w.abs()), "{what}[{i}]: {g} against {w}");
        }
    }

    /// Each shape the models use: 3 x 3 same and stride 2, 1 x 1, 4 x 4
    /// stride 2, odd sizes, one image and several.
    fn shapes() -> Vec<ConvGeometry> {
        [
            ([5, 3, 7, 6], [4, 3, 3, 3], [1, 1], [1, 1]),
            ([6, 4, 8, 8], [5, 4, 3, 3], [2, 2], [1, 1]),
            ([3, 6, 5, 5], [2, 6, 1, 1], [1, 1], [0, 0]),
            ([1, 2, 9, 7], [3, 2, 4, 4], [2, 2], [1, 1]),
            ([9, 1, 4, 4], [2, 1, 3, 3], [1, 1], [0, 0]),
            ([2, 3, 7, 9], [2, 3, 3, 3], [2, 2], [0, 0]),
            ([2, 2, 3, 3], [2, 2, 3, 3], [1, 1], [2, 2]),
            // Three products of 16, 16 and 8 images (4 x 4 outputs), 1 x 1 and 3 x 3.
            ([40, 2, 4, 4], [3, 2, 3, 3], [1, 1], [1, 1]),
            ([40, 2, 4, 4], [3, 2, 1, 1], [1, 1], [0, 0]),
            // Outputs wide enough to be copied row by row, stride 1 and 2.
            ([2, 2, 5, 20], [3, 2, 3, 3], [1, 1], [1, 1]),
            ([2, 2, 6, 37], [2, 2, 3, 3], [2, 2], [1, 1]),
        ]
        .into_iter()
        .map(|(x, w, s, p)| ConvGeometry::new(x, w, s, p).unwrap())
        .collect()
    }

    #[test]
    fn forward_matches_the_definition() {
        for g in shapes() {
            let (x, w, bias) = (values(g.batch * g.x_len(), 1), values(g.c_out * g.k(), 2), values(g.c_out, 3));
            close(&g.forward(&x, &w, Some(&bias)), &naive(&g, &x, &w, &bias), &format!("{g:?} y"));
            close(&g.forward(&x, &w, None), &naive(&g, &x, &w, &vec![0.0; g.c_out]), &format!("{g:?} y without bias"));
        }
    }

    /// Each gradient against the derivative of sum(y * dy) by central
    /// differences of the definition (linear, so exact up to rounding).
    #[test]
    fn gradients_match_finite_differences() {
        for g in shapes() {
            let (x, w, bias, dy) = (values(g.batch * g.x_len(), 4), values(g.c_out * g.k(), 5), values(g.c_out, 6), values(g.batch * g.y_len(), 7));
            let objective = |x: &[f32], w: &[f32], bias: &[f32]| naive(&g, x, w, bias).iter().zip(&dy).map(|(y, d)| y * *d as f64).sum::<f64>();
            let diff = |v: &[f32], i: usize, f: &dyn Fn(&[f32]) -> f64| {
                let (mut up, mut down) = (v.to_vec(), v.to_vec());
                up[i] += 0.5;
                down[i] -= 0.5;
                f(&up) - f(&down)
            };
            let dx = g.backward_x(&w, &dy);
            let want: Vec<f64> = (0..x.len()).map(|i| diff(&x, i, &|v| objective(v, &w, &bias))).collect();
            close(&dx, &want, &format!("{g:?} dx"));
            let (dw, db) = g.backward_params(&x, &dy);
            let want: Vec<f64> = (0..w.len()).map(|i| diff(&w, i, &|v| objective(&x, v, &bias))).collect();
            close(&dw, &want, &format!("{g:?} dw"));
            let want: Vec<f64> = (0..bias.len()).map(|i| diff(&bias, i, &|v| objective(&x, &w, v))).collect();
            close(&db, &want, &format!("{g:?} db"));
        }
    }

    /// The transposed convolution is the adjoint of the convolution:
    /// <conv(x), u> = <x, transposed(u)>, and its bias is added per channel.
    #[test]
    fn transposed_is_the_adjoint() {
        for g in shapes() {
            let (x, w, u, bias) = (values(g.batch * g.x_len(), 8), values(g.c_out * g.k(), 9), values(g.batch * g.y_len(), 10), values(g.c_in, 11));
            let lhs: f64 = naive(&g, &x, &w, &vec![0.0; g.c_out]).iter().zip(&u).map(|(a, b)| a * *b as f64).sum();
            let t = g.transposed(&u, &w, None);
            let rhs: f64 = t.iter().zip(&x).map(|(a, b)| *a as f64 * *b as f64).sum();
            assert!((lhs - rhs).abs() < 1e-3 * (1.0 + lhs.abs()), "{g:?}: {lhs} against {rhs}");
            let with_bias = g.transposed(&u, &w, Some(&bias));
            let plane = g.h * g.w;
            for (i, (a, b)) in with_bias.iter().zip(&t).enumerate() {
                assert!((a - b - bias[(i / plane) % g.c_in]).abs() < 1e-5, "{g:?} bias at {i}");
            }
            let sums = ConvGeometry::channel_sums(&u, g.batch, g.c_out);
            for (c, s) in sums.iter().enumerate() {
                let want: f64 = u.chunks(g.ho * g.wo).enumerate().filter(|(i, _)| i % g.c_out == c).flat_map(|(_, p)| p).map(|v| *v as f64).sum();
                assert!((*s as f64 - want).abs() < 1e-3 * (1.0 + want.abs()), "{g:?} channel {c}: {s} against {want}");
            }
        }
    }

    #[test]
    fn shapes_that_do_not_fit_are_refused() {
        assert!(ConvGeometry::new([1, 3, 8, 8], [4, 2, 3, 3], [1, 1], [1, 1]).is_none(), "channels");
        assert!(ConvGeometry::new([1, 3, 2, 2], [4, 3, 5, 5], [1, 1], [1, 1]).is_none(), "kernel larger than the padded input");
        assert!(ConvGeometry::new([1, 3, 8, 8], [4, 3, 3, 3], [0, 1], [1, 1]).is_none(), "stride 0");
    }
}

//! 8-bit images: PNG writing (atomic, through `tensor_io::write_atomic`; the
//! `cli` feature) and a compositor that lays several images out in a grid or
//! strip.

use anyhow::bail;

/// A row-major 8-bit image with 1 (grey), 3 (RGB) or 4 (RGBA) channels.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub channels: u8,
    pub data: Vec<u8>,
}

impl Image {
    /// An image from its pixels; errors on a channel count other than
    /// 1/3/4 or a data length other than width·height·channels.
    pub fn new(width: u32, height: u32, channels: u8, data: Vec<u8>) -> anyhow::Result<Image> {
        if !matches!(channels, 1 | 3 | 4) {
            bail!("image: {channels} channels (1 grey, 3 RGB or 4 RGBA expected)");
        }
        let want = width as usize * height as usize * channels as usize;
        if data.len() != want {
            bail!(
                "image {width}x{height}x{channels}: {} bytes, expected {want}",
                data.len()
            );
        }
        Ok(Image {
            width,
            height,
            channels,
            data,
        })
    }

    /// A width×height RGB image of one colour.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Image {
        let n = width as usize * height as usize;
        Image {
            width,
            height,
            channels: 3,
            data: rgb.repeat(n),
        }
    }

    /// A grey image: 255 where `mask` is set, 0 elsewhere.
    pub fn from_mask(width: u32, height: u32, mask: &[bool]) -> anyhow::Result<Image> {
        Image::new(
            width,
            height,
            1,
            mask.iter().map(|&m| if m { 255 } else { 0 }).collect(),
        )
    }

    /// The pixel at (x, y) as RGB (grey is replicated, alpha dropped).
    pub fn rgb_at(&self, x: u32, y: u32) -> [u8; 3] {
        let c = self.channels as usize;
        let i = (y as usize * self.width as usize + x as usize) * c;
        match c {
            1 => [self.data[i]; 3],
            _ => [self.data[i], self.data[i + 1], self.data[i + 2]],
        }
    }

    /// The image as RGB.
    pub fn to_rgb(&self) -> Image {
        if self.channels == 3 {
            return self.clone();
        }
        let mut data = Vec::with_capacity(self.width as usize * self.height as usize * 3);
        for y in 0..self.height {
            for x in 0..self.width {
                data.extend_from_slice(&self.rgb_at(x, y));
            }
        }
        Image {
            width: self.width,
            height: self.height,
            channels: 3,
            data,
        }
    }

    /// Copies `src` (converted to this image's channels, which must be 3 or
    /// 4) with its top-left corner at (x, y), clipped to this image.
    fn blit(&mut self, src: &Image, x: u32, y: u32) {
        let c = self.channels as usize;
        for sy in 0..src.height {
            let ty = y + sy;
            if ty >= self.height {
                break;
            }
            for sx in 0..src.width {
                let tx = x + sx;
                if tx >= self.width {
                    break;
                }
                let i = (ty as usize * self.width as usize + tx as usize) * c;
                let rgb = src.rgb_at(sx, sy);
                self.data[i..i + 3].copy_from_slice(&rgb);
                if c == 4 {
                    self.data[i + 3] = 255;
                }
            }
        }
    }
}

/// PNG output needs the png crate: the `cli` feature.
#[cfg(feature = "cli")]
impl Image {
    /// The PNG encoding of the image.
    pub fn encode_png(&self) -> anyhow::Result<Vec<u8>> {
        use anyhow::Context as _;
        let mut bytes = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut bytes, self.width, self.height);
            encoder.set_color(match self.channels {
                1 => png::ColorType::Grayscale,
                3 => png::ColorType::Rgb,
                4 => png::ColorType::Rgba,
                c => bail!("encoding a PNG: {c} channels"),
            });
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().context("writing the PNG header")?;
            writer
                .write_image_data(&self.data)
                .context("writing the PNG pixels")?;
            writer.finish().context("finishing the PNG")?;
        }
        Ok(bytes)
    }

    /// Writes the image as a PNG file, atomically (temporary file + rename).
    pub fn write_png(&self, path: &std::path::Path) -> anyhow::Result<()> {
        use anyhow::Context as _;
        let bytes = self
            .encode_png()
            .with_context(|| format!("encoding {}", path.display()))?;
        crate::tensor_io::write_atomic(path, &bytes)
    }
}

/// Lays `images` out row by row, `columns` per row, each in a cell as large
/// as the largest image (top-left aligned), with `margin` pixels of
/// `background` around and between cells. The result is RGB.
pub fn grid(
    images: &[&Image],
    columns: usize,
    margin: u32,
    background: [u8; 3],
) -> anyhow::Result<Image> {
    if images.is_empty() || columns == 0 {
        bail!(
            "image grid of {} images in {columns} columns: need at least one of each",
            images.len()
        );
    }
    let columns = columns.min(images.len());
    let rows = images.len().div_ceil(columns);
    let cell_w = images.iter().map(|i| i.width).max().unwrap_or(0);
    let cell_h = images.iter().map(|i| i.height).max().unwrap_or(0);
    let width = columns as u32 * (cell_w + margin) + margin;
    let height = rows as u32 * (cell_h + margin) + margin;
    let mut out = Image::filled(width, height, background);
    for (k, img) in images.iter().enumerate() {
        let (col, row) = ((k % columns) as u32, (k / columns) as u32);
        out.blit(
            img,
            margin + col * (cell_w + margin),
            margin + row * (cell_h + margin),
        );
    }
    Ok(out)
}

/// `images` side by side in one row (a Figure-6 style strip).
pub fn strip(images: &[&Image], margin: u32, background: [u8; 3]) -> anyhow::Result<Image> {
    grid(images, images.len().max(1), margin, background)
}

/// A text-free colour legend: one `size`×`size` swatch per colour, in a row
/// with `margin` pixels of `background` around and between them.
pub fn swatches(
    colors: &[[u8; 3]],
    size: u32,
    margin: u32,
    background: [u8; 3],
) -> anyhow::Result<Image> {
    let tiles: Vec<Image> = colors
        .iter()
        .map(|&c| Image::filled(size, size, c))
        .collect();
    let refs: Vec<&Image> = tiles.iter().collect();
    strip(&refs, margin, background)
}

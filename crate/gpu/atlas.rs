//! Layout of a batch of equally sized images in one 2D texture (an atlas): the renderer writes
//! candidate `i` into tile `i`, and the loss kernels read the tiles straight from the texture.

/// Tiles of `tile_width` x `tile_height` pixels, `columns` per row, tile `i` at
/// column `i % columns`, row `i / columns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AtlasLayout {
    /// Width of one tile (one image) in pixels.
    pub tile_width: u32,
    /// Height of one tile in pixels.
    pub tile_height: u32,
    /// Tiles per atlas row.
    pub columns: u32,
    /// Number of tiles the atlas holds.
    pub capacity: u32,
}

impl AtlasLayout {
    /// The widest layout of `count` tiles that fits `max_dim` (the device's max 2D texture size).
    /// Returns `None` if not even one tile fits.
    pub fn fit(tile_width: u32, tile_height: u32, count: u32, max_dim: u32) -> Option<Self> {
        if tile_width == 0
            || tile_height == 0
            || tile_width > max_dim
            || tile_height > max_dim
            || count == 0
        {
            return None;
        }
        let max_cols = max_dim / tile_width;
        let max_rows = max_dim / tile_height;
        let columns = count.min(max_cols);
        let rows = count.div_ceil(columns).min(max_rows);
        Some(Self {
            tile_width,
            tile_height,
            columns,
            capacity: (columns * rows).min(count),
        })
    }

    /// Rows of tiles in use.
    pub fn rows(&self) -> u32 {
        self.capacity.div_ceil(self.columns)
    }

    /// Atlas texture size in pixels.
    pub fn size(&self) -> (u32, u32) {
        (
            self.columns * self.tile_width,
            self.rows() * self.tile_height,
        )
    }

    /// Pixel origin (x, y) of tile `i`.
    pub fn origin(&self, i: u32) -> (u32, u32) {
        (
            (i % self.columns) * self.tile_width,
            (i / self.columns) * self.tile_height,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_respects_the_texture_limit() {
        let l = AtlasLayout::fit(480, 360, 100, 8192).expect("fits");
        assert_eq!(l.columns, 17);
        assert!(l.size().0 <= 8192 && l.size().1 <= 8192);
        assert_eq!(l.capacity, 100);
        assert_eq!(l.origin(18), (480, 360));
        let big = AtlasLayout::fit(480, 360, 10_000, 8192).expect("fits");
        assert_eq!(big.capacity, 17 * 22);
        assert!(AtlasLayout::fit(9000, 10, 1, 8192).is_none());
    }
}

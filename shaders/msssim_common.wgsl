// Shared by every MS-SSIM kernel: sizes, the per-level and per-chunk parameters and one set of
// bindings (one pipeline layout for all kernels; each kernel uses a subset). The driver
// (crate/gpu/msssim/kernels.rs) puts GAUSS, EXPONENTS, PAPER, C1 and C2 (the CPU twin's constants,
// crate/cpu/msssim.rs) and TILE, BLOCK_W, BLOCK_H (crate/gpu/msssim/plan.rs) in front of this file.
//
// Layouts, f32 arrays, images planar [image][channel][row][col] within each level, levels one after
// the other (level-major), "z" = image * CHANNELS + channel:
//   pyr      rendered images at all levels          (level 0 from the atlas, then pooled)
//   tgt      per level: y [3][h][w], mu_y [3][hv][wv], sigma_yy [3][hv][wv]   (from the CPU twin)
//   partials per level: [z][block] sums of the cs (levels 0..3) or ssim (level 4) map
//   stats    per image: d(value)/d(mean[level][channel]) / pixels of that level's map, then the value
//   gmap     one level's [z][3][hv][wv] d(value)/d(mu_x, e_xx, e_xy)
//   grad     d(value)/d(x) at all levels, the layout of pyr

// TILE: side of the TILE x TILE workgroups of the per-pixel kernels (gather, pool).
// BLOCK_W x BLOCK_H: the block of output one workgroup of the blur kernels (level, grad) covers,
// one invocation per column.
const WIN: u32 = 11u;             // Gaussian taps
const SPAN: u32 = BLOCK_H + WIN - 1u;   // input rows one block of output needs
const LEVELS: u32 = 5u;
const CHANNELS: u32 = 3u;
const STATS: u32 = 16u;           // f32 per image in `stats`

struct Level {
    h: u32, w: u32,               // level image size
    hv: u32, wv: u32,             // valid map size (h - 10, w - 10)
    tiles_x: u32, tiles_y: u32,   // BLOCK_W x BLOCK_H blocks covering the valid map
    use_ssim: u32,                // 1 on the last level: its mean ssim counts, else the mean cs
    level: u32,
    x_off: u32,                   // this level in pyr
    t_off: u32,                   // this level in tgt
    part_off: u32,                // this level in partials
    g_off: u32,                   // this level in grad
    nh: u32, nw: u32,             // next level's size
    nx_off: u32,                  // next level in pyr
    ng_off: u32,                  // next level in grad
}

// A Level padded to 256 bytes (the uniform offset alignment), so that one buffer serves as the
// dynamic-offset `lv` and as the array `levels`.
struct LevelSlot {
    l: Level,
    pad: array<vec4<u32>, 12>,
}

// One chunk of a batch: tiles tile0 .. tile0 + count of the atlas.
struct Chunk {
    tile0: u32,
    count: u32,
    out_off: u32,                 // where the chunk's first value goes in `out`
    columns: u32,                 // atlas tiles per row
}

@group(0) @binding(0) var<uniform> lv: Level;
@group(0) @binding(1) var<storage, read_write> pyr: array<f32>;
@group(0) @binding(2) var<storage, read> tgt: array<f32>;
@group(0) @binding(3) var<storage, read_write> partials: array<f32>;
@group(0) @binding(4) var<storage, read_write> stats: array<f32>;
@group(0) @binding(5) var<storage, read_write> gmap: array<f32>;
@group(0) @binding(6) var<storage, read_write> grad: array<f32>;
@group(0) @binding(7) var<uniform> levels: array<LevelSlot, LEVELS>;
@group(1) @binding(0) var<uniform> ck: Chunk;
@group(1) @binding(1) var atlas: texture_2d<f32>;
@group(1) @binding(2) var<storage, read_write> out: array<f32>;

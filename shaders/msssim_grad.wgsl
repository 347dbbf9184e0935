// Backward of one level for a block of the level image of one image channel, BLOCK_W columns
// (one per invocation) by BLOCK_H rows: the transposed valid blur of the three derivative maps in
// `gmap` (out[p] = sum_k g[k] map[p - k]: along the rows of the SPAN map rows from WIN - 1 above
// the block into a private array, then along the column), then d/dx = g_mu + 2 x g_xx + y g_xy
// plus a quarter of the next level's gradient at the pooled cell the pixel fell into. Run from
// the last level down. Twins: `blur_transposed`, `pool_parent` and `Target::ms_ssim_grad` in
// crate/cpu/msssim.rs. Dispatch (ceil(w / BLOCK_W), ceil(h / BLOCK_H), images * 3).

var<private> hrow: array<vec3<f32>, SPAN>;   // map rows row0 - (WIN - 1) .. row0 + BLOCK_H, blurred along the row

@compute @workgroup_size(BLOCK_W)
fn grad_level(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let z = wid.z;
    let col = wid.x * BLOCK_W + li;
    let row0 = wid.y * BLOCK_H;
    if (col >= lv.w) {
        return;
    }
    let vplane = lv.hv * lv.wv;
    let map_base = z * 3u * vplane;
    // Map columns col - k for taps k with 0 <= col - k < wv.
    let k_lo = select(0u, col + 1u - lv.wv, col + 1u > lv.wv);
    let k_hi = min(WIN, col + 1u);
    for (var r = 0u; r < SPAN; r++) {
        var acc = vec3<f32>(0.0);
        let map_row = i32(row0 + r) - i32(WIN - 1u);
        if (map_row >= 0 && u32(map_row) < lv.hv) {
            let row_base = map_base + u32(map_row) * lv.wv + col;
            for (var k = k_lo; k < k_hi; k++) {
                let i = row_base - k;
                acc += GAUSS[k] * vec3<f32>(gmap[i], gmap[i + vplane], gmap[i + 2u * vplane]);
            }
        }
        hrow[r] = acc;
    }
    let rows = min(BLOCK_H, lv.h - row0);
    let plane = lv.h * lv.w;
    for (var r = 0u; r < rows; r++) {
        // Map row (row0 + r) - k is hrow[r + WIN - 1 - k].
        var g = vec3<f32>(0.0);
        for (var k = 0u; k < WIN; k++) {
            g += GAUSS[k] * hrow[r + WIN - 1u - k];
        }
        let row = row0 + r;
        let i = row * lv.w + col;
        let x = pyr[lv.x_off + z * plane + i];
        let y = tgt[lv.t_off + (z % CHANNELS) * plane + i];
        var dx = g.x + 2.0 * x * g.y + y * g.z;
        if (lv.level + 1u < LEVELS) {
            let parent = ((row + lv.h % 2u) / 2u) * lv.nw + (col + lv.w % 2u) / 2u;
            dx += 0.25 * grad[lv.ng_off + z * lv.nh * lv.nw + parent];
        }
        grad[lv.g_off + z * plane + i] = dx;
    }
}

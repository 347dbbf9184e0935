// One level of MS-SSIM for a block of the valid map of one image channel: BLOCK_W columns (one
// per invocation) by BLOCK_H rows. Each invocation blurs x, x² and xy along the rows of its
// column's SPAN input rows (valid, 11 taps) into a private array, then along the column, and
// forms cs and ssim per pixel; no workgroup memory is needed until the final sum. `level_sums`
// reduces the block's cs (or ssim on the last level) to one partial sum; `level_grad` writes the
// per-pixel derivatives of the value w.r.t. the blurred moments, scaled by the upstream
// coefficient from `stats`. Twins: `moments`, `pixel_terms` and `Target::forward` in
// crate/cpu/msssim.rs. Dispatch (tiles_x, tiles_y, images * 3).

var<private> hrow: array<vec3<f32>, SPAN>;   // row blurs of x, x², xy at this column
var<workgroup> red: array<f32, BLOCK_W>;

// cs and ssim at one pixel and their derivatives w.r.t. (mu_x, e_xx, e_xy), e = blur of x², xy.
struct Terms {
    cs: f32,
    ssim: f32,
    d_cs: vec3<f32>,
    d_ssim: vec3<f32>,
}

fn pixel_terms(mu_x: f32, e_xx: f32, e_xy: f32, mu_y: f32, sigma_yy: f32) -> Terms {
    let sigma_xx = e_xx - mu_x * mu_x;
    let sigma_xy = e_xy - mu_x * mu_y;
    let den_cs = sigma_xx + sigma_yy + C2;
    let cs = (2.0 * sigma_xy + C2) / den_cs;
    let den_l = mu_x * mu_x + mu_y * mu_y + C1;
    let lum = (2.0 * mu_x * mu_y + C1) / den_l;
    // sigma_xy = e_xy - mu_x mu_y and sigma_xx = e_xx - mu_x² carry the mu_x dependence.
    let d_cs = vec3<f32>((2.0 * mu_x * cs - 2.0 * mu_y) / den_cs, -cs / den_cs, 2.0 / den_cs);
    let d_lum = 2.0 * (mu_y - mu_x * lum) / den_l;
    let d_ssim = vec3<f32>(d_lum * cs + lum * d_cs.x, lum * d_cs.y, lum * d_cs.z);
    return Terms(cs, lum * cs, d_cs, d_ssim);
}

// Fills hrow with the row blurs of input rows row0 .. row0 + SPAN at valid column col of image
// plane z (rows past the image are left zero: they only feed rows past the valid map).
fn blur_rows(z: u32, col: u32, row0: u32) {
    let plane = lv.h * lv.w;
    let x_base = lv.x_off + z * plane + col;
    let y_base = lv.t_off + (z % CHANNELS) * plane + col;
    for (var r = 0u; r < SPAN; r++) {
        let row = row0 + r;
        var acc = vec3<f32>(0.0);
        if (row < lv.h) {
            for (var k = 0u; k < WIN; k++) {
                let xv = pyr[x_base + row * lv.w + k];
                acc += GAUSS[k] * vec3<f32>(xv, xv * xv, xv * tgt[y_base + row * lv.w + k]);
            }
        }
        hrow[r] = acc;
    }
}

// The terms at valid pixel (row0 + r, col) from hrow: (mu_x, e_xx, e_xy) along the column.
fn terms_at(z: u32, col: u32, row0: u32, r: u32) -> Terms {
    var m = vec3<f32>(0.0);
    for (var k = 0u; k < WIN; k++) {
        m += GAUSS[k] * hrow[r + k];
    }
    let vplane = lv.hv * lv.wv;
    let i = (z % CHANNELS) * vplane + (row0 + r) * lv.wv + col;
    let stats_base = lv.t_off + CHANNELS * lv.h * lv.w;
    return pixel_terms(m.x, m.y, m.z, tgt[stats_base + i], tgt[stats_base + CHANNELS * vplane + i]);
}

@compute @workgroup_size(BLOCK_W)
fn level_sums(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let col = wid.x * BLOCK_W + li;
    let row0 = wid.y * BLOCK_H;
    let rows = min(BLOCK_H, lv.hv - row0);
    var sum = 0.0;
    if (col < lv.wv) {
        blur_rows(wid.z, col, row0);
        for (var r = 0u; r < rows; r++) {
            let t = terms_at(wid.z, col, row0, r);
            sum += select(t.cs, t.ssim, lv.use_ssim != 0u);
        }
    }
    red[li] = sum;
    workgroupBarrier();
    if (li == 0u) {
        var total = 0.0;
        for (var i = 0u; i < BLOCK_W; i++) {
            total += red[i];
        }
        partials[lv.part_off + (wid.z * lv.tiles_y + wid.y) * lv.tiles_x + wid.x] = total;
    }
}

@compute @workgroup_size(BLOCK_W)
fn level_grad(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let col = wid.x * BLOCK_W + li;
    let row0 = wid.y * BLOCK_H;
    if (col >= lv.wv) {
        return;
    }
    let rows = min(BLOCK_H, lv.hv - row0);
    let img = wid.z / CHANNELS;
    let scale = stats[img * STATS + lv.level * CHANNELS + wid.z % CHANNELS];
    let vplane = lv.hv * lv.wv;
    blur_rows(wid.z, col, row0);
    for (var r = 0u; r < rows; r++) {
        let t = terms_at(wid.z, col, row0, r);
        let d = scale * select(t.d_cs, t.d_ssim, lv.use_ssim != 0u);
        let base = wid.z * 3u * vplane + (row0 + r) * lv.wv + col;
        gmap[base] = d.x;
        gmap[base + vplane] = d.y;
        gmap[base + 2u * vplane] = d.z;
    }
}

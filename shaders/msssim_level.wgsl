// One level of MS-SSIM for a TILE x TILE tile of the valid map of one image channel: load the
// HALO x HALO input of x and y into workgroup memory, blur x, x² and xy horizontally then
// vertically (valid, separable), form cs and ssim per pixel. `level_sums` reduces the tile's
// cs (or ssim on the last level) to one partial sum; `level_grad` writes the per-pixel
// derivatives of the value w.r.t. the blurred moments, scaled by the upstream coefficient from
// `stats`. Twins: `moments`, `pixel_terms` and `Target::forward` in crate/cpu/msssim.rs.
// Dispatch (tiles_x, tiles_y, images * 3).

var<workgroup> xs: array<f32, 676>;    // HALO x HALO of x
var<workgroup> ys: array<f32, 676>;    // HALO x HALO of y
var<workgroup> hb: array<f32, 1248>;   // 3 x HALO rows x TILE cols: blurs of x, x², xy along rows
var<workgroup> red: array<f32, 256>;   // reduction scratch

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

// (mu_x, e_xx, e_xy) at this invocation's pixel of the tile (garbage outside the valid map).
fn tile_moments(lid: vec3<u32>, wid: vec3<u32>) -> vec3<f32> {
    let c = wid.z % CHANNELS;
    let row0 = wid.y * TILE;
    let col0 = wid.x * TILE;
    let plane = lv.h * lv.w;
    let x_base = lv.x_off + wid.z * plane;
    let y_base = lv.t_off + c * plane;
    let li = lid.y * TILE + lid.x;
    for (var i = li; i < HALO * HALO; i += TILE * TILE) {
        let r = row0 + i / HALO;
        let q = col0 + i % HALO;
        var xv = 0.0;
        var yv = 0.0;
        if (r < lv.h && q < lv.w) {
            xv = pyr[x_base + r * lv.w + q];
            yv = tgt[y_base + r * lv.w + q];
        }
        xs[i] = xv;
        ys[i] = yv;
    }
    workgroupBarrier();
    for (var i = li; i < HALO * TILE; i += TILE * TILE) {
        let r = i / TILE;
        let q = i % TILE;
        var acc = vec3<f32>(0.0);
        for (var k = 0u; k < WIN; k++) {
            let s = r * HALO + q + k;
            let xv = xs[s];
            acc += GAUSS[k] * vec3<f32>(xv, xv * xv, xv * ys[s]);
        }
        hb[i] = acc.x;
        hb[HALO * TILE + i] = acc.y;
        hb[2u * HALO * TILE + i] = acc.z;
    }
    workgroupBarrier();
    var acc = vec3<f32>(0.0);
    for (var k = 0u; k < WIN; k++) {
        let s = (lid.y + k) * TILE + lid.x;
        acc += GAUSS[k] * vec3<f32>(hb[s], hb[HALO * TILE + s], hb[2u * HALO * TILE + s]);
    }
    return acc;
}

// The terms at valid pixel (row, col) of channel c.
fn terms_at(m: vec3<f32>, c: u32, row: u32, col: u32) -> Terms {
    let vplane = lv.hv * lv.wv;
    let i = c * vplane + row * lv.wv + col;
    let stats_base = lv.t_off + CHANNELS * lv.h * lv.w;
    return pixel_terms(m.x, m.y, m.z, tgt[stats_base + i], tgt[stats_base + CHANNELS * vplane + i]);
}

@compute @workgroup_size(16, 16)
fn level_sums(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let m = tile_moments(lid, wid);
    let row = wid.y * TILE + lid.y;
    let col = wid.x * TILE + lid.x;
    var v = 0.0;
    if (row < lv.hv && col < lv.wv) {
        let t = terms_at(m, wid.z % CHANNELS, row, col);
        v = select(t.cs, t.ssim, lv.use_ssim != 0u);
    }
    let li = lid.y * TILE + lid.x;
    red[li] = v;
    workgroupBarrier();
    for (var s = TILE * TILE / 2u; s > 0u; s >>= 1u) {
        if (li < s) {
            red[li] += red[li + s];
        }
        workgroupBarrier();
    }
    if (li == 0u) {
        partials[lv.part_off + (wid.z * lv.tiles_y + wid.y) * lv.tiles_x + wid.x] = red[0];
    }
}

@compute @workgroup_size(16, 16)
fn level_grad(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let m = tile_moments(lid, wid);
    let row = wid.y * TILE + lid.y;
    let col = wid.x * TILE + lid.x;
    if (row >= lv.hv || col >= lv.wv) {
        return;
    }
    let img = wid.z / CHANNELS;
    let c = wid.z % CHANNELS;
    let t = terms_at(m, c, row, col);
    let scale = stats[img * STATS + lv.level * CHANNELS + c];
    let d = scale * select(t.d_cs, t.d_ssim, lv.use_ssim != 0u);
    let vplane = lv.hv * lv.wv;
    let base = wid.z * 3u * vplane + row * lv.wv + col;
    gmap[base] = d.x;
    gmap[base + vplane] = d.y;
    gmap[base + 2u * vplane] = d.z;
}

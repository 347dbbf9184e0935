// Backward of one level for a TILE x TILE tile of the level image of one image channel: the
// transposed valid blur of the three derivative maps in `gmap` (out[p] = sum_k g[k] map[p - k],
// so the HALO starts WIN - 1 before the tile), then d/dx = g_mu + 2 x g_xx + y g_xy plus a quarter
// of the next level's gradient at the pooled cell the pixel fell into. Run from the last level
// down. Twins: `blur_transposed`, `pool_parent` and `Target::ms_ssim_grad` in crate/cpu/msssim.rs.
// Dispatch (ceil(w/16), ceil(h/16), images * 3).

var<workgroup> gs: array<f32, 2028>;   // 3 maps x HALO x HALO
var<workgroup> vt: array<f32, 1248>;   // 3 maps x TILE rows x HALO cols, blurred along columns

@compute @workgroup_size(16, 16)
fn grad_level(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let z = wid.z;
    let c = z % CHANNELS;
    let row0 = wid.y * TILE;
    let col0 = wid.x * TILE;
    let vplane = lv.hv * lv.wv;
    let li = lid.y * TILE + lid.x;
    for (var i = li; i < HALO * HALO; i += TILE * TILE) {
        let r = i32(row0 + i / HALO) - i32(WIN - 1u);
        let q = i32(col0 + i % HALO) - i32(WIN - 1u);
        var v = vec3<f32>(0.0);
        if (r >= 0 && q >= 0 && u32(r) < lv.hv && u32(q) < lv.wv) {
            let base = z * 3u * vplane + u32(r) * lv.wv + u32(q);
            v = vec3<f32>(gmap[base], gmap[base + vplane], gmap[base + 2u * vplane]);
        }
        gs[i] = v.x;
        gs[HALO * HALO + i] = v.y;
        gs[2u * HALO * HALO + i] = v.z;
    }
    workgroupBarrier();
    // Row p - k of the map is halo row (p - row0) + (WIN - 1 - k): tap j = WIN - 1 - k.
    for (var i = li; i < TILE * HALO; i += TILE * TILE) {
        let r = i / HALO;
        let q = i % HALO;
        var acc = vec3<f32>(0.0);
        for (var j = 0u; j < WIN; j++) {
            let s = (r + j) * HALO + q;
            acc += GAUSS[WIN - 1u - j] * vec3<f32>(gs[s], gs[HALO * HALO + s], gs[2u * HALO * HALO + s]);
        }
        vt[i] = acc.x;
        vt[TILE * HALO + i] = acc.y;
        vt[2u * TILE * HALO + i] = acc.z;
    }
    workgroupBarrier();
    let row = row0 + lid.y;
    let col = col0 + lid.x;
    if (row >= lv.h || col >= lv.w) {
        return;
    }
    var g = vec3<f32>(0.0);
    for (var j = 0u; j < WIN; j++) {
        let s = lid.y * HALO + lid.x + j;
        g += GAUSS[WIN - 1u - j] * vec3<f32>(vt[s], vt[TILE * HALO + s], vt[2u * TILE * HALO + s]);
    }
    let plane = lv.h * lv.w;
    let i = row * lv.w + col;
    let x = pyr[lv.x_off + z * plane + i];
    let y = tgt[lv.t_off + c * plane + i];
    var dx = g.x + 2.0 * x * g.y + y * g.z;
    if (lv.level + 1u < LEVELS) {
        let parent = ((row + lv.h % 2u) / 2u) * lv.nw + (col + lv.w % 2u) / 2u;
        dx += 0.25 * grad[lv.ng_off + z * lv.nh * lv.nw + parent];
    }
    grad[lv.g_off + z * plane + i] = dx;
}

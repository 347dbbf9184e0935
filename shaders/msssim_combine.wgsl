// Per image: the mean cs (levels 0..3) and ssim (level 4) of each channel from the blocks' partial
// sums (strided loads, then a tree in workgroup memory), then the level combination of the
// variant, PAPER and EXPONENTS being generated constants. Writes the value to out[ck.out_off +
// image] and, for the backward kernels, d(value)/d(mean) / pixels into `stats`. Twin: `combine`
// in crate/cpu/msssim.rs. Dispatch (images, 1, 1).

var<workgroup> red: array<f32, 256>;
var<workgroup> means: array<f32, 15>;   // [level][channel]

// max(v, 0)^e with 0^e = 0 (e > 0).
fn relu_pow(v: f32, e: f32) -> f32 {
    if (v > 0.0) {
        return pow(v, e);
    }
    return 0.0;
}

fn finish(img: u32) {
    var coef: array<f32, 15>;
    var value = 0.0;
    if (PAPER) {
        var mapped: array<f32, 5>;
        value = 1.0;
        for (var l = 0u; l < LEVELS; l++) {
            var m = 0.0;
            for (var c = 0u; c < CHANNELS; c++) {
                m += means[l * CHANNELS + c] / f32(CHANNELS);
            }
            mapped[l] = 0.5 * (m + 1.0);
            value *= relu_pow(mapped[l], EXPONENTS[l]);
        }
        for (var l = 0u; l < LEVELS; l++) {
            if (mapped[l] > 0.0) {
                for (var c = 0u; c < CHANNELS; c++) {
                    coef[l * CHANNELS + c] = value * EXPONENTS[l] / mapped[l] * 0.5 / f32(CHANNELS);
                }
            }
        }
    } else {
        for (var c = 0u; c < CHANNELS; c++) {
            var prod = 1.0;
            for (var l = 0u; l < LEVELS; l++) {
                prod *= relu_pow(means[l * CHANNELS + c], EXPONENTS[l]);
            }
            for (var l = 0u; l < LEVELS; l++) {
                let v = means[l * CHANNELS + c];
                if (v > 0.0) {
                    coef[l * CHANNELS + c] = prod * EXPONENTS[l] / v / f32(CHANNELS);
                }
            }
            value += prod / f32(CHANNELS);
        }
    }
    out[ck.out_off + img] = value;
    for (var l = 0u; l < LEVELS; l++) {
        let pixels = f32(levels[l].l.hv * levels[l].l.wv);
        for (var c = 0u; c < CHANNELS; c++) {
            stats[img * STATS + l * CHANNELS + c] = coef[l * CHANNELS + c] / pixels;
        }
    }
    stats[img * STATS + LEVELS * CHANNELS] = value;
}

@compute @workgroup_size(256)
fn combine(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let img = wid.x;
    for (var l = 0u; l < LEVELS; l++) {
        let lvl = levels[l].l;
        let tiles = lvl.tiles_x * lvl.tiles_y;
        for (var c = 0u; c < CHANNELS; c++) {
            let base = lvl.part_off + (img * CHANNELS + c) * tiles;
            var s = 0.0;
            for (var i = li; i < tiles; i += 256u) {
                s += partials[base + i];
            }
            red[li] = s;
            workgroupBarrier();
            for (var k = 128u; k > 0u; k >>= 1u) {
                if (li < k) {
                    red[li] += red[li + k];
                }
                workgroupBarrier();
            }
            if (li == 0u) {
                means[l * CHANNELS + c] = red[0] / f32(lvl.hv * lvl.wv);
            }
            workgroupBarrier();
        }
    }
    if (li == 0u) {
        finish(img);
    }
}

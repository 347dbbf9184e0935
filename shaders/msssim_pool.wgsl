// 2x2 average pooling of level lv.level into the next level, padding (h%2, w%2) on both sides
// counted as zeros (only the leading pad is ever inside a window). Twin: `pool` in
// crate/cpu/msssim.rs. Dispatch (ceil(nw / TILE), ceil(nh / TILE), images * 3).

@compute @workgroup_size(TILE, TILE)
fn pool(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let row = gid.y;
    let z = gid.z;
    if (col >= lv.nw || row >= lv.nh) {
        return;
    }
    let ph = lv.h % 2u;
    let pw = lv.w % 2u;
    let src = lv.x_off + z * lv.h * lv.w;
    var sum = 0.0;
    for (var a = 0u; a < 2u; a++) {
        for (var b = 0u; b < 2u; b++) {
            // Padded coordinates 2row+a, 2col+b; the image starts at (ph, pw).
            let r = 2u * row + a;
            let q = 2u * col + b;
            if (r >= ph && r - ph < lv.h && q >= pw && q - pw < lv.w) {
                sum += pyr[src + (r - ph) * lv.w + q - pw];
            }
        }
    }
    pyr[lv.nx_off + z * lv.nh * lv.nw + row * lv.nw + col] = 0.25 * sum;
}

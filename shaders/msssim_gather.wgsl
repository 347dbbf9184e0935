// Level 0 of the pyramid from the atlas: tile ck.tile0 + image, channels .rgb of an Rgba32Float
// texture, into pyr as [image][channel][row][col]. Dispatch (ceil(w / TILE), ceil(h / TILE), images).

@compute @workgroup_size(TILE, TILE)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let row = gid.y;
    let img = gid.z;
    if (col >= lv.w || row >= lv.h) {
        return;
    }
    let tile = ck.tile0 + img;
    let origin = vec2<u32>((tile % ck.columns) * lv.w, (tile / ck.columns) * lv.h);
    let p = textureLoad(atlas, origin + vec2<u32>(col, row), 0);
    let plane = lv.h * lv.w;
    let base = lv.x_off + img * CHANNELS * plane + row * lv.w + col;
    pyr[base] = p.r;
    pyr[base + plane] = p.g;
    pyr[base + 2u * plane] = p.b;
}

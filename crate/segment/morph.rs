//! Binary morphology on a grid: connected components, the largest one, small holes, erosion and dilation
//! (chessboard distance).

/// Label of pixels outside every component.
pub const UNLABELLED: u32 = u32::MAX;

/// 4-connected components of the `member` pixels of a `w` x `h` grid, where neighbours are joined only if
/// `joined(i, j)`. Returns each pixel's component (or [`UNLABELLED`]) and each component's size.
pub fn components(
    w: usize,
    h: usize,
    member: &[bool],
    joined: impl Fn(usize, usize) -> bool,
) -> (Vec<u32>, Vec<usize>) {
    let mut label = vec![UNLABELLED; w * h];
    let mut sizes = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !member[start] || label[start] != UNLABELLED {
            continue;
        }
        let id = sizes.len() as u32;
        let mut size = 0;
        label[start] = id;
        stack.push(start);
        while let Some(p) = stack.pop() {
            size += 1;
            let (x, y) = (p % w, p / w);
            let mut visit = |q: usize| {
                if member[q] && label[q] == UNLABELLED && joined(p, q) {
                    label[q] = id;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < w {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - w);
            }
            if y + 1 < h {
                visit(p + w);
            }
        }
        sizes.push(size);
    }
    (label, sizes)
}

/// Keeps the component of `mask` that overlaps `seeds` most (the largest one where none does).
pub fn keep_best(w: usize, h: usize, mask: &mut [bool], seeds: Option<&[bool]>) {
    let (label, sizes) = components(w, h, mask, |_, _| true);
    if sizes.len() <= 1 {
        return;
    }
    let mut score: Vec<(usize, usize)> = sizes.iter().map(|&s| (0, s)).collect();
    if let Some(seeds) = seeds {
        for (l, &s) in label.iter().zip(seeds) {
            if *l != UNLABELLED && s {
                score[*l as usize].0 += 1;
            }
        }
    }
    let best = (0..score.len()).max_by_key(|&i| score[i]).unwrap_or(0) as u32;
    for (m, l) in mask.iter_mut().zip(&label) {
        *m = *l == best;
    }
}

/// Fills the holes of `mask` (background components that do not touch the grid's border) of at most
/// `max_area` pixels.
pub fn fill_holes(w: usize, h: usize, mask: &mut [bool], max_area: usize) {
    let background: Vec<bool> = mask.iter().map(|&m| !m).collect();
    let (label, sizes) = components(w, h, &background, |_, _| true);
    let mut border = vec![false; sizes.len()];
    for p in 0..w * h {
        let (x, y) = (p % w, p / w);
        if (x == 0 || y == 0 || x + 1 == w || y + 1 == h) && label[p] != UNLABELLED {
            border[label[p] as usize] = true;
        }
    }
    for (m, l) in mask.iter_mut().zip(&label) {
        if *l != UNLABELLED && !border[*l as usize] && sizes[*l as usize] <= max_area {
            *m = true;
        }
    }
}

/// Chessboard distance from each pixel to the nearest set pixel of `target` (`u32::MAX / 2` if none).
pub fn distance_to(w: usize, h: usize, target: &[bool]) -> Vec<u32> {
    let far = u32::MAX / 2;
    let mut d: Vec<u32> = target.iter().map(|&t| if t { 0 } else { far }).collect();
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let mut v = d[p];
            if x > 0 {
                v = v.min(d[p - 1] + 1);
            }
            if y > 0 {
                v = v.min(d[p - w] + 1);
                if x > 0 {
                    v = v.min(d[p - w - 1] + 1);
                }
                if x + 1 < w {
                    v = v.min(d[p - w + 1] + 1);
                }
            }
            d[p] = v;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let p = y * w + x;
            let mut v = d[p];
            if x + 1 < w {
                v = v.min(d[p + 1] + 1);
            }
            if y + 1 < h {
                v = v.min(d[p + w] + 1);
                if x + 1 < w {
                    v = v.min(d[p + w + 1] + 1);
                }
                if x > 0 {
                    v = v.min(d[p + w - 1] + 1);
                }
            }
            d[p] = v;
        }
    }
    d
}

/// `mask` grown by `r` pixels.
pub fn dilate(w: usize, h: usize, mask: &[bool], r: u32) -> Vec<bool> {
    distance_to(w, h, mask).iter().map(|&d| d <= r).collect()
}

/// `mask` shrunk by `r` pixels (the grid's outside counts as background).
pub fn erode(w: usize, h: usize, mask: &[bool], r: u32) -> Vec<bool> {
    // Background padded around the grid, so a pixel on the border is one step from the outside.
    let (pw, ph) = (w + 2, h + 2);
    let mut outside = vec![true; pw * ph];
    for y in 0..h {
        for x in 0..w {
            outside[(y + 1) * pw + x + 1] = !mask[y * w + x];
        }
    }
    let d = distance_to(pw, ph, &outside);
    (0..w * h)
        .map(|p| d[(p / w + 1) * pw + p % w + 1] > r)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: &[&str]) -> (usize, usize, Vec<bool>) {
        let w = rows[0].len();
        let cells = rows
            .iter()
            .flat_map(|r| r.bytes().map(|b| b == b'#'))
            .collect();
        (w, rows.len(), cells)
    }

    #[test]
    fn components_holes_and_the_largest_part() {
        let (w, h, mut m) = grid(&["#####...", "#..##..#", "#####...", "........"]);
        let (_, sizes) = components(w, h, &m, |_, _| true);
        assert_eq!(sizes, vec![13, 1]);
        fill_holes(w, h, &mut m, 1);
        assert_eq!(m.iter().filter(|&&v| v).count(), 14);
        fill_holes(w, h, &mut m, 2);
        assert_eq!(m.iter().filter(|&&v| v).count(), 16);
        keep_best(w, h, &mut m, None);
        assert_eq!(m.iter().filter(|&&v| v).count(), 15);
        let mut seeds = vec![false; w * h];
        seeds[15] = true;
        let (_, _, mut m2) = grid(&["#####...", "#..##..#", "#####...", "........"]);
        keep_best(w, h, &mut m2, Some(&seeds));
        assert_eq!(m2.iter().filter(|&&v| v).count(), 1);
    }

    #[test]
    fn erosion_and_dilation_by_chessboard_distance() {
        let (w, h, m) = grid(&[
            ".......", ".#####.", ".#####.", ".#####.", ".#####.", ".#####.", ".......",
        ]);
        let e = erode(w, h, &m, 1);
        assert_eq!(e.iter().filter(|&&v| v).count(), 9);
        let e2 = erode(w, h, &m, 2);
        assert_eq!(e2.iter().filter(|&&v| v).count(), 1);
        let d = dilate(w, h, &e2, 1);
        assert_eq!(d.iter().filter(|&&v| v).count(), 9);
        assert_eq!(dilate(w, h, &m, 1).iter().filter(|&&v| v).count(), 49);
    }
}

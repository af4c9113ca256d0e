//! A bounding-volume hierarchy over the truth's triangles: binned SAH, f64 boxes, rays from one
//! origin (the camera), closest hit with the brute-force rule kept exactly.
//!
//! The hit rule is the caller's: `closest` hands every triangle whose box the ray may touch to a
//! closure that returns the hit's ray parameter (or none), and keeps the smallest `t`, ties to the
//! smaller triangle index: exactly what a loop over all triangles in index order keeps with a
//! strict `<`. A box is only a filter, so it must never reject a triangle the closure would accept:
//! the boxes are padded by a relative margin far above the rounding of the closure's own
//! arithmetic, and a subtree is culled only when its entry is strictly beyond the best hit.
//! (The `bvh` crate is f32 with its own hit test; exactness against the f64 brute force decides.)

use glam::DVec3;

/// Triangles per leaf at most; SAH may stop earlier.
const MAX_LEAF: usize = 4;
/// SAH bins per axis.
const BINS: usize = 16;
/// Deepest node: a deeper subtree becomes one (large) leaf, so traversal fits a fixed stack.
const MAX_DEPTH: usize = 48;
/// Box padding relative to the scene's extent (f64 rounding of a hit is ~1e-16 relative).
const PAD_RELATIVE: f64 = 1e-9;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: DVec3,
    pub max: DVec3,
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        min: DVec3::splat(f64::INFINITY),
        max: DVec3::splat(f64::NEG_INFINITY),
    };

    pub fn of_points(points: &[DVec3]) -> Aabb {
        points.iter().fold(Aabb::EMPTY, |b, &p| Aabb {
            min: b.min.min(p),
            max: b.max.max(p),
        })
    }

    fn union(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    fn area(self) -> f64 {
        let e = (self.max - self.min).max(DVec3::ZERO);
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    }

    fn centre(self) -> DVec3 {
        (self.min + self.max) * 0.5
    }

    fn is_finite(self) -> bool {
        self.min.is_finite() && self.max.is_finite()
    }

    /// Where the ray enters the box (a parameter ≤ its true entry), or none when it misses.
    /// A zero direction component gives ±∞ (or NaN at a slab face, which `min`/`max` ignore:
    /// that slab then does not constrain, erring towards a visit).
    fn entry(self, origin: DVec3, inv: DVec3) -> Option<f64> {
        let a = (self.min - origin) * inv;
        let b = (self.max - origin) * inv;
        let near = a.min(b);
        let far = a.max(b);
        let t0 = near.x.max(near.y).max(near.z);
        let t1 = far.x.min(far.y).min(far.z);
        // Outward rounding of the slab arithmetic: a relative slack on both ends.
        let slack = 1e-9 * t0.abs().max(t1.abs());
        (t0 <= t1 + slack && t1 + slack >= 0.0).then_some(t0 - slack)
    }
}

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: first index into `order` and count (> 0). Inner: `first` = right child, the left
    /// child is the next node; count = 0.
    first: u32,
    count: u32,
}

/// The hierarchy. Items whose box is not finite never enter it; `closest` tests them always.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
    unbounded: Vec<u32>,
}

impl Bvh {
    /// `boxes[i]` = the box of item i, or none for an item that can never be hit.
    pub fn build(boxes: &[Option<Aabb>]) -> Bvh {
        let scene = boxes
            .iter()
            .flatten()
            .filter(|b| b.is_finite())
            .fold(Aabb::EMPTY, |a, &b| a.union(b));
        let pad = if scene.is_finite() {
            PAD_RELATIVE * (scene.max - scene.min).max_element().max(1.0)
                + PAD_RELATIVE * scene.min.abs().max(scene.max.abs()).max_element()
        } else {
            0.0
        };
        let mut items = Vec::new();
        let mut unbounded = Vec::new();
        for (i, b) in boxes.iter().enumerate() {
            match b {
                Some(b) if b.is_finite() => items.push((
                    i as u32,
                    Aabb {
                        min: b.min - DVec3::splat(pad),
                        max: b.max + DVec3::splat(pad),
                    },
                )),
                Some(_) => unbounded.push(i as u32),
                None => {}
            }
        }
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * items.len().max(1)),
            order: Vec::with_capacity(items.len()),
            unbounded,
        };
        if !items.is_empty() {
            bvh.split(&mut items, 0);
        }
        bvh
    }

    /// Append the subtree of `items` and return its node index.
    fn split(&mut self, items: &mut [(u32, Aabb)], depth: usize) -> usize {
        let bounds = items.iter().fold(Aabb::EMPTY, |a, it| a.union(it.1));
        let at = self.nodes.len();
        self.nodes.push(Node {
            bounds,
            first: 0,
            count: 0,
        });
        let cut = if items.len() <= MAX_LEAF || depth >= MAX_DEPTH {
            None
        } else {
            sah_cut(items, bounds)
        };
        match cut {
            None => {
                self.nodes[at].first = self.order.len() as u32;
                self.nodes[at].count = items.len() as u32;
                self.order.extend(items.iter().map(|it| it.0));
            }
            Some(mid) => {
                let (left, right) = items.split_at_mut(mid);
                self.split(left, depth + 1);
                let r = self.split(right, depth + 1);
                self.nodes[at].first = r as u32;
            }
        }
        at
    }

    /// The closest accepted item: `test(i, bound)` gives the ray parameter of item i's hit or
    /// none (and may say none for a hit beyond `bound`, the best t so far, which cannot win); the
    /// smallest t wins, ties to the smaller index.
    pub fn closest<H>(
        &self,
        origin: DVec3,
        dir: DVec3,
        mut test: impl FnMut(usize, f64) -> Option<(f64, H)>,
    ) -> Option<(usize, f64, H)> {
        let mut best: Option<(usize, f64, H)> = None;
        let mut offer = |i: usize, best: &mut Option<(usize, f64, H)>| {
            let bound = best.as_ref().map_or(f64::INFINITY, |b| b.1);
            if let Some((t, h)) = test(i, bound) {
                let better = match best {
                    None => true,
                    Some((bi, bt, _)) => t < *bt || (t == *bt && i < *bi),
                };
                if better {
                    *best = Some((i, t, h));
                }
            }
        };
        for &i in &self.unbounded {
            offer(i as usize, &mut best);
        }
        if self.nodes.is_empty() {
            return best;
        }
        let inv = dir.recip();
        let beyond =
            |t: f64, best: &Option<(usize, f64, H)>| best.as_ref().is_some_and(|b| t > b.1);
        // Each visit pops one node and pushes at most two: depth + 2 entries suffice.
        let mut stack = [(0usize, 0.0f64); MAX_DEPTH + 2];
        let mut top = 0;
        if let Some(t) = self.nodes[0].bounds.entry(origin, inv) {
            stack[0] = (0, t);
            top = 1;
        }
        while top > 0 {
            top -= 1;
            let (n, t_entry) = stack[top];
            if beyond(t_entry, &best) {
                continue;
            }
            let node = self.nodes[n];
            if node.count > 0 {
                let s = node.first as usize;
                for &i in &self.order[s..s + node.count as usize] {
                    offer(i as usize, &mut best);
                }
                continue;
            }
            let (l, r) = (n + 1, node.first as usize);
            let tl = self.nodes[l].bounds.entry(origin, inv);
            let tr = self.nodes[r].bounds.entry(origin, inv);
            // Push the farther first so the nearer is visited first.
            let mut push = |e: (usize, f64)| {
                stack[top] = e;
                top += 1;
            };
            match (tl, tr) {
                (Some(a), Some(b)) if a <= b => {
                    push((r, b));
                    push((l, a));
                }
                (Some(a), Some(b)) => {
                    push((l, a));
                    push((r, b));
                }
                (Some(a), None) => push((l, a)),
                (None, Some(b)) => push((r, b)),
                (None, None) => {}
            }
        }
        best
    }
}

/// Binned SAH over the centroids' widest axis: the item count left of the cut, after reordering
/// `items`, or none when no cut beats a leaf. Ties in cost go to the lower bin (deterministic).
fn sah_cut(items: &mut [(u32, Aabb)], bounds: Aabb) -> Option<usize> {
    let cb = items.iter().fold(Aabb::EMPTY, |a, it| {
        let c = it.1.centre();
        Aabb {
            min: a.min.min(c),
            max: a.max.max(c),
        }
    });
    let ext = cb.max - cb.min;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let bin_of = |it: &(u32, Aabb)| -> usize {
        if ext[axis] <= 0.0 {
            return 0;
        }
        let f = (it.1.centre()[axis] - cb.min[axis]) / ext[axis];
        ((f * BINS as f64) as usize).min(BINS - 1)
    };
    if ext[axis] <= 0.0 {
        // All centroids coincide: split by index order so the tree still terminates.
        if items.len() > MAX_LEAF {
            return Some(items.len() / 2);
        }
        return None;
    }
    let mut bin_box = [Aabb::EMPTY; BINS];
    let mut bin_count = [0usize; BINS];
    for it in items.iter() {
        let b = bin_of(it);
        bin_box[b] = bin_box[b].union(it.1);
        bin_count[b] += 1;
    }
    // Cost of cutting after bin k (left = bins 0..=k).
    let mut right_area = [0.0; BINS];
    let mut right_count = [0usize; BINS];
    let (mut acc, mut cnt) = (Aabb::EMPTY, 0);
    for k in (1..BINS).rev() {
        acc = acc.union(bin_box[k]);
        cnt += bin_count[k];
        right_area[k] = acc.area();
        right_count[k] = cnt;
    }
    let (mut acc, mut cnt) = (Aabb::EMPTY, 0);
    let mut best: Option<(f64, usize)> = None;
    for k in 0..BINS - 1 {
        acc = acc.union(bin_box[k]);
        cnt += bin_count[k];
        let rc = right_count[k + 1];
        if cnt == 0 || rc == 0 {
            continue;
        }
        let cost = acc.area() * cnt as f64 + right_area[k + 1] * rc as f64;
        if best.is_none_or(|b| cost < b.0) {
            best = Some((cost, k));
        }
    }
    let leaf_cost = bounds.area() * items.len() as f64;
    match best {
        Some((cost, k)) if cost < leaf_cost || items.len() > 4 * MAX_LEAF => {
            // Stable partition keeps the order deterministic.
            let (mut left, mut right): (Vec<_>, Vec<_>) =
                items.iter().partition(|it| bin_of(it) <= k);
            let n = left.len();
            left.append(&mut right);
            items.copy_from_slice(&left);
            Some(n)
        }
        Some(_) => None,
        None if items.len() > MAX_LEAF => Some(items.len() / 2),
        None => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_enter_and_miss() {
        let b = Aabb::of_points(&[DVec3::new(1.0, -1.0, -1.0), DVec3::new(2.0, 1.0, 1.0)]);
        let o = DVec3::ZERO;
        let d = DVec3::X;
        let t = b.entry(o, d.recip()).unwrap();
        assert!((t - 1.0).abs() < 1e-6);
        assert!(b.entry(o, (-d).recip()).is_none());
        let up = DVec3::new(1.0, 5.0, 0.0);
        assert!(b.entry(o, up.recip()).is_none());
    }

    #[test]
    fn closest_keeps_smallest_t_and_lowest_index_on_ties() {
        // Items on the x axis at t = index / 2 (rounded down): pairs tie.
        let boxes: Vec<Option<Aabb>> = (0..40)
            .map(|i| {
                let x = 1.0 + (i / 2) as f64;
                Some(Aabb::of_points(&[
                    DVec3::new(x, -0.5, -0.5),
                    DVec3::new(x, 0.5, 0.5),
                ]))
            })
            .collect();
        let bvh = Bvh::build(&boxes);
        let hit = bvh.closest(DVec3::ZERO, DVec3::X, |i, _| {
            (i >= 7).then_some((1.0 + (i / 2) as f64, ()))
        });
        // i = 7 has t = 4, i = 8 t = 5: 7 wins; with 6 excluded nothing ties it.
        assert_eq!(hit.map(|h| (h.0, h.1)), Some((7, 4.0)));
        let hit = bvh.closest(DVec3::ZERO, DVec3::X, |i, _| {
            (i >= 8).then_some((1.0 + (i / 2) as f64, ()))
        });
        assert_eq!(
            hit.map(|h| h.0),
            Some(8),
            "8 and 9 tie at t = 5: the lower index"
        );
    }
}

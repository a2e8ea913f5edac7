//! Memory plan: intermediate tensors share textures by lifetime.
//!
//! Each tensor lives from the node that writes it first to the node that reads it last
//! (inclusive; network inputs from the start, results to the end). Tensors of the same
//! width and height (the network has a handful of such classes: H/2, H/4 maps and volumes,
//! D/8 volumes, full resolution) can share one texture when their lifetimes are disjoint;
//! the texture then has as many layers as its largest tenant. Assignment is greedy, largest
//! tensor first, into the first texture whose tenants are all dead or not yet born (as
//! ratchet's and ggml's allocators do). A node never reads and writes one texture, since
//! its inputs and outputs are all live at that node.

use crate::spec::Shape;

/// Where tensor `i` lives.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Physical texture of each tensor.
    pub slot: Vec<usize>,
    /// Physical textures: width, height, layers.
    pub textures: Vec<(u32, u32, u32)>,
}

impl Plan {
    /// Bytes of all planned textures.
    pub fn bytes(&self) -> u64 {
        self.textures.iter().map(|&(w, h, l)| w as u64 * h as u64 * l as u64 * 16).sum()
    }
}

/// Plans `shapes` with inclusive lifetimes `live[i] = (first, last)` node indices.
pub fn plan(shapes: &[Shape], live: &[(usize, usize)]) -> Plan {
    let mut order: Vec<usize> = (0..shapes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse((shapes[i].bytes(), std::cmp::Reverse(i))));
    let mut textures: Vec<(u32, u32, u32)> = Vec::new();
    let mut tenants: Vec<Vec<(usize, usize)>> = Vec::new();
    let mut slot = vec![usize::MAX; shapes.len()];
    for i in order {
        let s = shapes[i];
        let (a, b) = live[i];
        let fits = |t: usize, textures: &[(u32, u32, u32)], tenants: &[Vec<(usize, usize)>]| {
            let (w, h, _) = textures[t];
            w == s.w && h == s.h && tenants[t].iter().all(|&(c, d)| b < c || d < a)
        };
        let t = match (0..textures.len()).find(|&t| fits(t, &textures, &tenants)) {
            Some(t) => t,
            None => {
                textures.push((s.w, s.h, 0));
                tenants.push(Vec::new());
                textures.len() - 1
            }
        };
        textures[t].2 = textures[t].2.max(s.layers());
        tenants[t].push((a, b));
        slot[i] = t;
    }
    Plan { slot, textures }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disjoint_lifetimes_share_and_overlapping_do_not() {
        let s = Shape::map(8, 4, 4);
        let big = Shape::map(16, 4, 4);
        let other = Shape::map(8, 2, 2);
        // 0: [0,1], 1: [1,2] (overlaps 0), 2: [2,3] (free of 0), 3: other size, 4: big [4,5]
        let p = plan(&[s, s, s, other, big], &[(0, 1), (1, 2), (2, 3), (0, 5), (4, 5)]);
        assert_ne!(p.slot[0], p.slot[1]);
        assert_ne!(p.slot[1], p.slot[2]);
        assert_ne!(p.slot[3], p.slot[0]);
        // the big tensor is placed first; 0 and 2 (disjoint from it) may join it
        assert_eq!(p.slot[0], p.slot[4]);
        assert_eq!(p.textures.len(), 3);
        assert_eq!(p.textures[p.slot[4]].2, big.layers());
    }
}

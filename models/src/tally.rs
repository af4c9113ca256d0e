//! How counters merge: every counter of a run (functional counters, saturations, the work of
//! each map) is a plain struct of integers, merged field by field with `+=` (per-task counters
//! of a parallel replay fold into the run's). [`Merge`] says how one field merges; the
//! [`merge_fields!`](crate::merge_fields) macro writes the struct's `Merge` and `AddAssign` from
//! its field list, so a new counter is one field and one name in that list.

/// A counter that folds another of its kind into itself.
pub trait Merge {
    fn merge(&mut self, other: &Self);
}

impl Merge for u64 {
    #[inline]
    fn merge(&mut self, other: &u64) {
        *self += other;
    }
}

impl<T: Merge, const N: usize> Merge for [T; N] {
    fn merge(&mut self, other: &Self) {
        for (a, b) in self.iter_mut().zip(other) {
            a.merge(b);
        }
    }
}

/// A size or a setting recorded beside the counters (bytes per texel): merging keeps the
/// largest.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(transparent)]
pub struct Largest<T>(pub T);

impl<T: Ord + Copy> Merge for Largest<T> {
    fn merge(&mut self, other: &Self) {
        self.0 = self.0.max(other.0);
    }
}

/// `merge_fields!(Type { a, b, c })`: `Merge` for `Type` by merging each listed field, and
/// `AddAssign<&Type>` (and `AddAssign<Type>`) as that merge.
#[macro_export]
macro_rules! merge_fields {
    ($t:ty { $($field:ident),* $(,)? }) => {
        impl $crate::tally::Merge for $t {
            fn merge(&mut self, other: &Self) {
                $($crate::tally::Merge::merge(&mut self.$field, &other.$field);)*
            }
        }
        impl std::ops::AddAssign<&$t> for $t {
            fn add_assign(&mut self, other: &$t) {
                $crate::tally::Merge::merge(self, other);
            }
        }
        impl std::ops::AddAssign<$t> for $t {
            fn add_assign(&mut self, other: $t) {
                $crate::tally::Merge::merge(self, &other);
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default)]
    struct Pair {
        hits: u64,
        sizes: [u64; 2],
        bytes: Largest<u32>,
    }
    crate::merge_fields!(Pair { hits, sizes, bytes });

    #[test]
    fn fields_merge_by_their_kind() {
        let mut a = Pair {
            hits: 3,
            sizes: [1, 2],
            bytes: Largest(4),
        };
        a += &Pair {
            hits: 5,
            sizes: [10, 20],
            bytes: Largest(2),
        };
        assert_eq!((a.hits, a.sizes, a.bytes), (8, [11, 22], Largest(4)));
        a += Pair {
            bytes: Largest(12),
            ..Default::default()
        };
        assert_eq!((a.hits, a.bytes), (8, Largest(12)));
    }
}

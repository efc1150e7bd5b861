//! A fixed-size log-linear latency histogram (16 buckets per power of two, about 4 %
//! resolution), cheap to update on the hot path and to ship in a payload.

/// Sub-buckets per power of two.
pub const SUB_BUCKETS: usize = 16;
/// Powers of two covered: 1 ns up to 2^32 ns (4.3 s); larger values land in the last bucket.
pub const OCTAVES: usize = 32;
/// Total number of buckets.
pub const BUCKETS: usize = SUB_BUCKETS * OCTAVES;

/// The bucket that holds `ns`.
#[inline]
pub fn bucket(ns: u64) -> usize {
    if ns < SUB_BUCKETS as u64 {
        return ns as usize;
    }
    let msb = 63 - ns.leading_zeros() as usize; // >= 4
    let sub = ((ns >> (msb - 4)) & (SUB_BUCKETS as u64 - 1)) as usize;
    let idx = (msb - 3) * SUB_BUCKETS + sub;
    idx.min(BUCKETS - 1)
}

/// The smallest value that lands in bucket `idx`.
pub fn bucket_low(idx: usize) -> u64 {
    if idx < SUB_BUCKETS {
        return idx as u64;
    }
    let msb = idx / SUB_BUCKETS + 3;
    let sub = (idx % SUB_BUCKETS) as u64;
    (1u64 << msb) | (sub << (msb - 4))
}

/// The value that stands for bucket `idx`: the middle of its range.
pub fn bucket_mid(idx: usize) -> u64 {
    let lo = bucket_low(idx);
    let hi = if idx + 1 < BUCKETS {
        bucket_low(idx + 1)
    } else {
        lo * 2
    };
    lo + (hi - lo) / 2
}

/// The value at quantile `q` (0..=1) of the histogram, or `None` when it is empty.
pub fn quantile(hist: &[u64], q: f64) -> Option<u64> {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return None;
    }
    let rank = ((q * total as f64).ceil() as u64).clamp(1, total);
    let mut seen = 0;
    for (i, &c) in hist.iter().enumerate() {
        seen += c;
        if seen >= rank {
            return Some(bucket_mid(i));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotonic_and_tight() {
        let mut last = 0;
        for ns in [0u64, 1, 15, 16, 17, 100, 1000, 12_345, 1 << 20, 999_999_999] {
            let b = bucket(ns);
            assert!(b >= last);
            last = b;
            assert!(bucket_low(b) <= ns, "{ns}");
            if b + 1 < BUCKETS {
                assert!(bucket_low(b + 1) > ns, "{ns}");
            }
        }
    }

    #[test]
    fn quantiles_land_near_the_truth() {
        let mut h = vec![0u64; BUCKETS];
        for ns in 1..=10_000u64 {
            h[bucket(ns * 100)] += 1;
        }
        let p50 = quantile(&h, 0.5).unwrap() as f64;
        assert!((p50 - 500_000.0).abs() / 500_000.0 < 0.05, "{p50}");
        assert_eq!(quantile(&[0; 4], 0.5), None);
    }
}

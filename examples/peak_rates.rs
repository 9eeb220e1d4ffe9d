//! This core's f64 AVX-512 rates per CPU-second, for the roofline note of docs/bench.md
//! (`## bgn bench`): independent multiply-adds, divisions and square roots on 512-bit
//! registers, and read bandwidth from arrays of L2, L3 and DRAM size.
//!
//! `cargo run --release --example peak_rates` (x86-64 with AVX-512 only).
#![allow(clippy::needless_range_loop, reason = "lane loops, as in src/batched")]
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::hint::black_box;
    fn cpu_s() -> f64 {
        let s = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap();
        s.split_whitespace().next().unwrap().parse::<f64>().unwrap() * 1e-9
    }
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn addmul(n: usize) -> f64 {
        let mut a = [[1.0f64; 8]; 8];
        let m = black_box([0.9999999f64; 8]);
        let c = black_box([1e-7f64; 8]);
        for _ in 0..n {
            for k in 0..8 {
                for l in 0..8 {
                    a[k][l] = a[k][l] * m[l] + c[l];
                }
            }
        }
        a.iter().flatten().sum()
    }
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn div(n: usize) -> f64 {
        let mut a = [[1.0f64; 8]; 8];
        let d = black_box([1.0000001f64; 8]);
        for _ in 0..n {
            for k in 0..8 {
                for l in 0..8 {
                    a[k][l] = d[l] / a[k][l];
                }
            }
        }
        a.iter().flatten().sum()
    }
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn sqrt(n: usize) -> f64 {
        let mut a = [[1.5f64; 8]; 16];
        for _ in 0..n / 2 {
            for k in 0..16 {
                for l in 0..8 {
                    a[k][l] = a[k][l].sqrt() + 0.5;
                }
            }
        }
        a.iter().flatten().sum()
    }
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn bw(bytes: usize, reps: usize) -> f64 {
        let v = vec![[1.0f64; 32]; bytes / 256];
        let mut acc = [0.0f64; 32];
        for _ in 0..reps {
            for r in &v {
                for l in 0..32 {
                    acc[l] += r[l];
                }
            }
        }
        acc.iter().sum()
    }
    pub fn main() {
        if !is_x86_feature_detected!("avx512f") {
            eprintln!("this CPU has no AVX-512");
            return;
        }
        let n = 20_000_000;
        for (name, f, per) in [
            (
                "mul+add (2 flops)",
                addmul as unsafe fn(usize) -> f64,
                128.0,
            ),
            ("div", div, 64.0),
            ("sqrt+add", sqrt, 64.0),
        ] {
            let c0 = cpu_s();
            let r = unsafe { f(n) };
            let c = cpu_s() - c0;
            println!(
                "{name}: {:.2} G lane-ops/CPU-s ({r:.1})",
                per * n as f64 / c / 1e9
            );
        }
        for kb in [512usize, 16384, 262144] {
            let reps = (2_000_000_000 / (kb * 1024)).max(2);
            let c0 = cpu_s();
            let r = unsafe { bw(kb * 1024, reps) };
            let c = cpu_s() - c0;
            println!(
                "read {kb} KiB x {reps}: {:.1} GB/CPU-s ({r:.0})",
                (kb * 1024 * reps) as f64 / c / 1e9
            );
        }
    }
}

fn main() {
    #[cfg(target_arch = "x86_64")]
    x86::main();
    #[cfg(not(target_arch = "x86_64"))]
    eprintln!("this example measures x86-64 AVX-512 rates only");
}

//! Runs `Mnn::step` N times on a real input stream, for instruction counts
//! under valgrind's callgrind (see `benches/bench_cexport.py` and
//! `docs/flight_controller.md`).
//!
//! ```text
//! cargo run --release --example step_cost -- WEIGHTS INPUTS N
//! ```
//!
//! WEIGHTS (little-endian, written by `benches/bench_cexport.py`): u32 number
//! of levels L+1, u32 sizes N_0..N_L, u32 output_memory (0/1), then f64
//! arrays: for l = 1..L W^l, Q^l (row-major, N_l x N_{l-1}) and b^l; a^0..a^L;
//! c; input mean and std (N_0 each); output mean and std (N_L each).
//! INPUTS: u32 rows, then rows x N_0 raw f64 inputs.
//!
//! Each step standardises the raw input, calls `Mnn::step` and
//! un-standardises the output: the same work as one `<name>_step` of a C
//! header exported with the estimator's scaling. Rows are used cyclically and
//! the sum of all outputs is printed so nothing is optimised away.

use std::error::Error;
use std::fs;

use nalgebra::{DMatrix, DVector};
use snmnn::mnn::{Mnn, MnnConfig, NormMode};

struct Reader {
    data: Vec<u8>,
    pos: usize,
}

impl Reader {
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], Box<dyn Error>> {
        let end = self.pos + N;
        let chunk = self.data.get(self.pos..end).ok_or("file ends early")?;
        self.pos = end;
        Ok(chunk.try_into()?)
    }

    fn u32(&mut self) -> Result<usize, Box<dyn Error>> {
        Ok(u32::from_le_bytes(self.bytes::<4>()?) as usize)
    }

    fn f64s(&mut self, n: usize) -> Result<Vec<f64>, Box<dyn Error>> {
        (0..n)
            .map(|_| Ok(f64::from_le_bytes(self.bytes::<8>()?)))
            .collect()
    }
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, weights, inputs, steps] = args.as_slice() else {
        return Err("usage: step_cost WEIGHTS INPUTS N".into());
    };
    let steps: usize = steps.parse()?;

    let mut w = Reader {
        data: fs::read(weights)?,
        pos: 0,
    };
    let n_levels = w.u32()?;
    let sizes = (0..n_levels)
        .map(|_| w.u32())
        .collect::<Result<Vec<_>, _>>()?;
    let output_memory = w.u32()? != 0;
    let (&n_in, &n_out) = (
        sizes.first().ok_or("no sizes")?,
        sizes.last().ok_or("no sizes")?,
    );
    let cfg = MnnConfig {
        n_inputs: n_in,
        n_outputs: n_out,
        hidden: sizes.get(1..sizes.len() - 1).unwrap_or(&[]).to_vec(),
        gamma: None,
        norm: NormMode::Exact,
        power_iterations: 1,
        output_memory,
        seed: 0,
    };
    let mut net = Mnn::new(cfg)?;
    let mut p = net.params();
    for (l, win) in sizes.windows(2).enumerate() {
        let (fan_in, fan_out) = (win[0], win[1]);
        p.w[l] = DMatrix::from_row_slice(fan_out, fan_in, &w.f64s(fan_out * fan_in)?);
        p.q[l] = DMatrix::from_row_slice(fan_out, fan_in, &w.f64s(fan_out * fan_in)?);
        p.b[l] = DVector::from_vec(w.f64s(fan_out)?);
    }
    for (l, &n) in sizes.iter().enumerate() {
        p.a[l] = DVector::from_vec(w.f64s(n)?);
    }
    p.c = DVector::from_vec(w.f64s(n_out)?);
    net.set_params(p)?;
    let (in_mean, in_std) = (w.f64s(n_in)?, w.f64s(n_in)?);
    let (out_mean, out_std) = (w.f64s(n_out)?, w.f64s(n_out)?);

    let mut r = Reader {
        data: fs::read(inputs)?,
        pos: 0,
    };
    let rows = r.u32()?;
    let x = r.f64s(rows * n_in)?;
    if rows == 0 {
        return Err("no input rows".into());
    }

    let mut xs = vec![0.0; n_in];
    let mut sum = 0.0;
    net.reset();
    for k in 0..steps {
        let row = x
            .get((k % rows) * n_in..(k % rows + 1) * n_in)
            .ok_or("row")?;
        for (((s, &v), &m), &sd) in xs.iter_mut().zip(row).zip(&in_mean).zip(&in_std) {
            *s = (v - m) / sd;
        }
        let y = net.step(&xs)?;
        for ((&v, &m), &sd) in y.iter().zip(&out_mean).zip(&out_std) {
            sum += v * sd + m;
        }
    }
    println!("{sum:.17e}");
    Ok(())
}

//! Re-store a student checkpoint as f32, f16, bf16 or per-row int8 (`wary_nn::Storage`), for
//! shipping within the repository's size budget; reports the size and the largest weight change.
//!
//! ```sh
//! cargo run --release --example convert_student -- --input runs/finetune_uncertainty/student.safetensors \
//!   --output checkpoints/students/finetune_uncertainty/student.safetensors --storage i8
//! ```
//!
//! A fine-tuned student shares its frozen belief encoder/decoder with the distilled one it started
//! from: `--parent` stores only the tensors stage 3 trains (`--keep`, default `action.`) and refers
//! to the parent file for the rest (`Student::save_overlay`, refused if an omitted tensor differs
//! from the parent's):
//!
//! ```sh
//! cargo run --release --example convert_student -- --input runs/finetune_uncertainty/student.safetensors \
//!   --output checkpoints/students/finetune_uncertainty/student.safetensors --storage i8 \
//!   --parent checkpoints/students/distill_uncertainty/student.safetensors
//! ```
//!
//! In PyTorch an overlay is `sd = load_file(parent); sd.update(load_file(overlay))`.
//!
//! Loading (`wary_policy::Student::load`) reads every storage back as f32; in PyTorch an int8 tensor
//! `n` is `sd[n].float() * sd[n + ".qscale"].unsqueeze(-1)`. Writes the converted file (and a
//! `convert.json` with the figures into `--out`, default `runs/convert_student`) and prints one line.

use std::path::PathBuf;

use clap::{Parser, ValueEnum};
use wary::cli::{RunArgs, write_json};
use wary_nn::Storage;
use wary_policy::Student;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Kind {
    F32,
    F16,
    Bf16,
    I8,
}

#[derive(Parser)]
#[command(about = "Re-store a student checkpoint as f32 / f16 / bf16 / int8")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The student file to read.
    #[arg(long)]
    input: PathBuf,
    /// The file to write.
    #[arg(long)]
    output: PathBuf,
    /// Storage of the output.
    #[arg(long, value_enum, default_value = "f16")]
    storage: Kind,
    /// Write an overlay on this (already converted) student file: only the `--keep` tensors.
    #[arg(long)]
    parent: Option<PathBuf>,
    /// Name prefixes of the tensors an overlay stores (repeatable).
    #[arg(long, default_values_t = ["action.".to_string()])]
    keep: Vec<String>,
    /// Set the student's variance scale to this factor first (`Student::set_variance_scale`: the
    /// actions stay as they were), e.g. the one `calibrate_student` fitted for the overlay's parent
    /// (as it printed it: an overlay's config must equal its parent's exactly).
    #[arg(long)]
    variance_scale: Option<f32>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("convert_student")?;
    let mut s = Student::load(&args.input).map_err(|e| {
        anyhow::anyhow!(
            "cannot load {}: {e} (produce a student with `cargo run --release --example distill_student`)",
            args.input.display()
        )
    })?;
    if let Some(c) = args.variance_scale {
        s.set_variance_scale(c)?;
    }
    let storage = match args.storage {
        Kind::F32 => Storage::F32,
        Kind::F16 => Storage::F16,
        Kind::Bf16 => Storage::BF16,
        Kind::I8 => Storage::I8Rows,
    };
    if let Some(dir) = args.output.parent() {
        std::fs::create_dir_all(dir)?;
    }
    match &args.parent {
        Some(parent) => {
            let keep: Vec<&str> = args.keep.iter().map(String::as_str).collect();
            s.save_overlay(&args.output, storage, parent, &keep)?;
        }
        None => s.save_as(&args.output, storage)?,
    }
    let back = Student::load(&args.output)?;
    let mut worst: (f32, String) = (0.0, String::new());
    for ((_, name, a), (_, _, b)) in s.params().iter().zip(back.params().iter()) {
        let scale = a
            .data()
            .iter()
            .fold(0.0f32, |m, x| m.max(x.abs()))
            .max(1e-12);
        let err = a
            .data()
            .iter()
            .zip(b.data())
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
            / scale;
        if err > worst.0 {
            worst = (err, name.to_string());
        }
    }
    let (before, after) = (
        std::fs::metadata(&args.input)?.len(),
        std::fs::metadata(&args.output)?.len(),
    );
    write_json(
        &out.join("convert.json"),
        &serde_json::json!({
            "input": args.input.display().to_string(),
            "output": args.output.display().to_string(),
            "storage": format!("{storage:?}"),
            "parent": args.parent.as_ref().map(|p| p.display().to_string()),
            "kept": args.parent.as_ref().map(|_| &args.keep),
            "variance_scale": s.config().variance_scale,
            "bytes_before": before,
            "bytes_after": after,
            "max_relative_weight_change": worst.0,
            "worst_tensor": worst.1,
        }),
    )?;
    println!(
        "{} → {} as {storage:?}: {:.1} MB → {:.1} MB; largest weight change {:.2e} of the tensor's max |w| ({})",
        args.input.display(),
        args.output.display(),
        before as f64 / 1e6,
        after as f64 / 1e6,
        worst.0,
        worst.1
    );
    Ok(())
}

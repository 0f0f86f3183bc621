//! `tuohy patient`: the model's view of a patient, as JSON.

use std::io::Write;

use serde::Serialize;
use tuohy_model::{Params, Patient, ScaledStack};

use crate::{PatientArgs, UsageError};

#[derive(Serialize)]
struct Layer<'a> {
    name: &'a str,
    top_mm: f64,
    thickness_mm: f64,
}

#[derive(Serialize)]
struct Report<'a> {
    weight_kg: f64,
    height_m: f64,
    age_years: f64,
    scale_factor: f64,
    bmi: f64,
    layers: Vec<Layer<'a>>,
    dse_mm: f64,
}

/// Validates the measures into a patient.
pub fn patient(args: PatientArgs) -> Result<Patient, UsageError> {
    Patient::new(args.weight_kg, args.height_m, args.age_years)
        .map_err(|e| UsageError(e.to_string()))
}

/// Prints the report.
pub fn run(params: &Params, args: PatientArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let p = patient(args)?;
    let stack = ScaledStack::for_patient(&params.stack, &p);
    let report = Report {
        weight_kg: p.weight_kg(),
        height_m: p.height_m(),
        age_years: p.age_years(),
        scale_factor: stack.scale_factor,
        bmi: p.bmi(),
        layers: stack
            .layers
            .iter()
            .map(|l| Layer {
                name: &l.name,
                top_mm: l.top_mm,
                thickness_mm: l.thickness_mm,
            })
            .collect(),
        dse_mm: stack.dse_mm(),
    };
    serde_json::to_writer_pretty(&mut *out, &report)?;
    writeln!(out)?;
    Ok(())
}

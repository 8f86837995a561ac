//! `canekf estimate`. PLACEHOLDER.
use crate::error::Result;

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_a: &Args) -> Result<()> {
    Ok(())
}

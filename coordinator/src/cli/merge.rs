//! `coordinator merge`: the shards of one sweep joined into one folder.

use std::path::PathBuf;

use clap::Args;

/// Flags of `coordinator merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Shard folders (outputs of `coordinator sweep --shard K/M`).
    #[arg(required = true, value_name = "SHARD_DIR")]
    pub shards: Vec<PathBuf>,
    /// The merged folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

impl MergeArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let n = crate::study::store::merge(&self.out, &self.shards)?;
        println!(
            "merged {} shard(s): {n} runs in {}",
            self.shards.len(),
            self.out.join("runs.csv").display()
        );
        Ok(())
    }
}

//! `coordinator report`: the figures, tables and tests of a sweep folder (or of
//! each sweep in a folder of them).

use std::path::PathBuf;

use clap::Args;

/// Flags of `coordinator report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A sweep folder, or a folder of sweep folders (one report each).
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Image format.
    #[arg(long, value_enum, default_value = "png")]
    pub format: ImageFormat,
}

/// Image format of `coordinator report`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ImageFormat {
    /// Bitmap.
    Png,
    /// Vector.
    Svg,
}

impl From<ImageFormat> for crate::study::report::Format {
    fn from(f: ImageFormat) -> Self {
        match f {
            ImageFormat::Png => crate::study::report::Format::Png,
            ImageFormat::Svg => crate::study::report::Format::Svg,
        }
    }
}

impl ReportArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        for d in crate::study::report::sweeps_in(&self.dir)? {
            let md = crate::study::report::report(&d, self.format.into())?;
            println!("wrote {}", md.display());
        }
        Ok(())
    }
}

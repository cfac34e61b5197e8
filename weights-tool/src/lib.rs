pub mod checkpoint;
pub mod config;
pub mod golden;
pub mod vocab;
pub mod convert;
pub mod fold;
pub mod sfw_edit;
pub mod sfw_writer;
pub mod conform;
pub mod quant;
pub mod model_header;
#[cfg(test)]
mod test_fixtures;

pub mod checkpoint;
pub mod config;
pub mod conform;
pub mod convert;
pub mod fold;
pub mod golden;
pub mod model_header;
pub mod quant;
pub mod sfw_edit;
pub mod sfw_writer;
#[cfg(test)]
mod test_fixtures;
pub mod vocab;

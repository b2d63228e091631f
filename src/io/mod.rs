pub mod rtdc_write;

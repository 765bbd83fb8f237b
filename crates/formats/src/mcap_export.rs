//! mcap_export

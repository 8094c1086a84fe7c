//! API tests: the real app on 127.0.0.1:0 with a temporary data folder.

mod bad_input;
mod browser;
mod cli;
mod clients;
mod contract;
mod docs_snippets;
mod examples;
mod fuzz_regressions;
mod lifecycle;
mod openapi;
mod oracle;
mod pipelines;
mod restart;
mod room_jobs;
mod room_vision_jobs;
mod security;
mod sonar_jobs;
mod support;

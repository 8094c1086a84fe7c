#!/usr/bin/env node
// Runs the Khronos glTF-Validator (npm `gltf-validator`, pinned in package.json) on glTF files.
//
// Usage: node validate-gltf.mjs [--full] FILE.glb [FILE ...]
//
// Prints one line of JSON per file:
//   {"file", "validatorVersion", "numErrors", "numWarnings", "numInfos", "numHints",
//    "messages": [{"code", "severity", "pointer", "message"}]}
// where severity is "error" | "warning" | "info" | "hint". With --full it prints the
// validator's whole report (pretty JSON) instead.
//
// Exit status: 0 when no file has errors, 1 when any file has errors, 2 when the arguments are
// wrong or a file cannot be read or parsed as glTF at all.

import { readFile } from 'node:fs/promises';
import validator from 'gltf-validator';

const SEVERITY = ['error', 'warning', 'info', 'hint'];

function summary(file, report) {
  const issues = report.issues;
  return {
    file,
    validatorVersion: report.validatorVersion,
    numErrors: issues.numErrors,
    numWarnings: issues.numWarnings,
    numInfos: issues.numInfos,
    numHints: issues.numHints,
    messages: issues.messages.map((m) => ({
      code: m.code,
      severity: SEVERITY[m.severity] ?? String(m.severity),
      pointer: m.pointer ?? null,
      message: m.message,
    })),
  };
}

async function main(argv) {
  const full = argv.includes('--full');
  const files = argv.filter((a) => a !== '--full');
  if (files.length === 0 || files.some((f) => f.startsWith('--'))) {
    console.error('usage: node validate-gltf.mjs [--full] FILE.glb [FILE ...]');
    return 2;
  }
  let status = 0;
  for (const file of files) {
    let report;
    try {
      const bytes = await readFile(file);
      report = await validator.validateBytes(new Uint8Array(bytes), {
        uri: file,
        maxIssues: 0,
        writeTimestamp: false,
      });
    } catch (error) {
      console.error(`${file}: ${error}`);
      status = 2;
      continue;
    }
    console.log(full ? JSON.stringify(report, null, 2) : JSON.stringify(summary(file, report)));
    if (report.issues.numErrors > 0 && status === 0) {
      status = 1;
    }
  }
  return status;
}

process.exitCode = await main(process.argv.slice(2));

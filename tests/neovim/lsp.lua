-- Opens a .lab file in headless Neovim with labflow as its language server, waits for the
-- diagnostics, writes them to the file named by LABFLOW_RESULT (one "line code message" per
-- line, lines one-based), and quits. With LABFLOW_DEFINITION_AT ("line:column", the line
-- one-based, the column zero-based) it then goes to the definition of the name there, as a
-- user would, and adds "definition FILE LINE COLUMN" for where the cursor lands. Written for
-- Neovim 0.7's built-in client.
local labflow = os.getenv("LABFLOW_BIN")
local result = os.getenv("LABFLOW_RESULT")
local file = os.getenv("LABFLOW_FILE")

vim.cmd("edit " .. vim.fn.fnameescape(file))
vim.bo.filetype = "lab"

local client = vim.lsp.start_client({
  name = "labflow",
  cmd = { labflow, "lsp" },
  root_dir = vim.fn.fnamemodify(file, ":p:h"),
})
if not client then
  vim.fn.writefile({ "error: the client did not start" }, result)
  vim.cmd("qall!")
end
vim.lsp.buf_attach_client(0, client)

local ok = vim.wait(15000, function()
  return #vim.diagnostic.get(0) > 0
end, 50)

local lines = {}
if not ok then
  table.insert(lines, "error: no diagnostics within 15 s")
end
for _, d in ipairs(vim.diagnostic.get(0)) do
  local code = d.code or (d.user_data and d.user_data.lsp and d.user_data.lsp.code) or "?"
  table.insert(lines, string.format("%d %s %s", d.lnum + 1, code, (d.message:gsub("\n.*", ""))))
end
local at = os.getenv("LABFLOW_DEFINITION_AT")
if at then
  local line, column = at:match("(%d+):(%d+)")
  vim.api.nvim_win_set_cursor(0, { tonumber(line), tonumber(column) })
  local before = vim.api.nvim_buf_get_name(0)
  vim.lsp.buf.definition()
  local jumped = vim.wait(10000, function()
    return vim.api.nvim_buf_get_name(0) ~= before
  end, 50)
  if jumped then
    local cursor = vim.api.nvim_win_get_cursor(0)
    local name = vim.fn.fnamemodify(vim.api.nvim_buf_get_name(0), ":t")
    table.insert(lines, string.format("definition %s %d %d", name, cursor[1], cursor[2]))
  else
    table.insert(lines, "error: go-to-definition did not jump within 10 s")
  end
end
vim.fn.writefile(lines, result)
vim.lsp.stop_client(client)
vim.cmd("qall!")
